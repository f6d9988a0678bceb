"""The flight log's per-frame Foxglove messages (``foxglove.FrameTransforms``, ``foxglove.PoseInFrame``)
encoded here as protobuf bytes, byte for byte as foxglove-sdk's ``encode()`` writes them.

Why: building the SDK's objects costs ~7 Python objects per pose, and poses are a third of a flight
log's messages (issue 17). The wire format is protobuf's (field key = number << 3 | wire type; doubles
little-endian, wire type 1; sub-messages length-delimited, wire type 2), with proto3's rule as the
SDK applies it: a scalar equal to zero (``-0.0`` included) is left out, a NaN is written, a present
sub-message is written even when empty. Tested against the SDK's ``encode()`` on random poses.

Layouts (foxglove schemas): ``Timestamp {1 sec: uint32, 2 nsec: uint32}``; ``Vector3 {1 x, 2 y, 3 z}``;
``Quaternion {1 x, 2 y, 3 z, 4 w}``; ``Pose {1 position, 2 orientation}``;
``FrameTransform {1 timestamp, 2 parent_frame_id, 3 child_frame_id, 4 translation, 5 rotation}``;
``FrameTransforms {1 transforms (repeated)}``; ``PoseInFrame {1 timestamp, 2 frame_id, 3 pose}``.
"""

from __future__ import annotations

import math
import struct

NS_PER_S = 1_000_000_000

# Everything non-zero (the usual pose): one struct call per message part, tags and lengths included.
# FrameTransform's translation (field 4, 27 bytes) and rotation (field 5, 36 bytes).
_TF_BODY = struct.Struct("<BBBdBdBdBBBdBdBdBd").pack
# PoseInFrame's pose (field 3, 67 bytes: Pose {1 position 27 bytes, 2 orientation 36 bytes}).
_POSE_BODY = struct.Struct("<BBBBBdBdBdBBBdBdBdBd").pack
# The same with a yaw-only rotation (x = y = 0: the estimate's), rotation 18 bytes.
_TF_BODY_YAW = struct.Struct("<BBBdBdBdBBBdBd").pack
_POSE_BODY_YAW = struct.Struct("<BBBBBdBdBdBBBdBd").pack
_DOUBLE = struct.Struct("<d").pack
_VEC3 = struct.Struct("<BdBdBd").pack
_QUAT = struct.Struct("<BdBdBdBd").pack
_YAW = struct.Struct("<BdBd").pack
_DOUBLE_KEYS = (b"\x09", b"\x11", b"\x19", b"\x21")  # fields 1..4, wire type 1


def varint(value: int) -> bytes:
    """Protobuf base-128 varint (a negative int as its 64-bit two's complement, as int64 is)."""
    if value < 0:
        value += 1 << 64
    if value < 0x80:
        return bytes((value,))
    if value < 0x4000:
        return bytes(((value & 0x7F) | 0x80, value >> 7))
    out = bytearray()
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _nsec_varint(value: int) -> bytes:
    """A nanosecond count (0 < value < 1e9 < 2**35): unrolled, this runs for every pose."""
    if value >= 0x10000000:
        return bytes(
            (
                (value & 0x7F) | 0x80,
                ((value >> 7) & 0x7F) | 0x80,
                ((value >> 14) & 0x7F) | 0x80,
                ((value >> 21) & 0x7F) | 0x80,
                value >> 28,
            )
        )
    if value >= 0x200000:
        return bytes(
            ((value & 0x7F) | 0x80, ((value >> 7) & 0x7F) | 0x80, ((value >> 14) & 0x7F) | 0x80, value >> 21)
        )
    return varint(value)


def field(key: bytes, body: bytes) -> bytes:
    """A length-delimited field (``key``: the field number and wire type 2, one byte)."""
    n = len(body)
    return key + (bytes((n,)) if n < 0x80 else varint(n)) + body


def doubles(*values: float) -> bytes:
    """A message of double fields 1..n (Vector3, Quaternion), zeros left out."""
    return b"".join([_DOUBLE_KEYS[i] + _DOUBLE(v) for i, v in enumerate(values) if v])


class StampEncoder:
    """``Timestamp`` field 1 of a message at ``ns`` (Unix nanoseconds). The seconds' varint is kept
    (it changes once a second) and the last stamp too (the truth and the estimate share a tick's)."""

    __slots__ = ("_ns", "_sec", "_sec_field", "_stamp")

    def __init__(self) -> None:
        self._sec = -1
        self._sec_field = b""
        self._ns = -1
        self._stamp = b""

    def __call__(self, ns: int) -> bytes:
        if ns == self._ns:
            return self._stamp
        sec, nsec = divmod(ns, NS_PER_S)
        if sec != self._sec:
            self._sec = sec
            self._sec_field = b"\x08" + varint(sec) if sec else b""
        body = self._sec_field + b"\x10" + _nsec_varint(nsec) if nsec else self._sec_field
        self._ns = ns
        self._stamp = stamp = b"\x0a" + bytes((len(body),)) + body  # <= 12 bytes: one length byte
        return stamp


class PoseEncoder:
    """One frame's ``FrameTransform`` (``parent`` -> ``child``; the transform's bytes, to be put in a
    ``FrameTransforms``) and its ``PoseInFrame`` (frame ``parent``), from the same numbers."""

    __slots__ = ("_pose_frame", "_tf_frames")

    def __init__(self, parent: str, child: str) -> None:
        self._pose_frame = field(b"\x12", parent.encode()) if parent else b""
        self._tf_frames = self._pose_frame + (field(b"\x1a", child.encode()) if child else b"")

    def encode(
        self, stamp: bytes, x: float, y: float, z: float, qx: float, qy: float, qz: float, qw: float
    ) -> tuple[bytes, bytes]:
        """``(FrameTransform, PoseInFrame)`` bytes; ``stamp`` from :class:`StampEncoder`."""
        if x and y and z and qx and qy and qz and qw:
            tf = _TF_BODY(0x22, 27, 9, x, 17, y, 25, z, 0x2A, 36, 9, qx, 17, qy, 25, qz, 33, qw)
            pose = _POSE_BODY(0x1A, 67, 0x0A, 27, 9, x, 17, y, 25, z, 0x12, 36, 9, qx, 17, qy, 25, qz, 33, qw)
            return stamp + self._tf_frames + tf, stamp + self._pose_frame + pose
        if x and y and z and qz and qw and not qx and not qy:  # a yaw-only rotation (the estimate's)
            tf = _TF_BODY_YAW(0x22, 27, 9, x, 17, y, 25, z, 0x2A, 18, 25, qz, 33, qw)
            pose = _POSE_BODY_YAW(0x1A, 49, 0x0A, 27, 9, x, 17, y, 25, z, 0x12, 18, 25, qz, 33, qw)
            return stamp + self._tf_frames + tf, stamp + self._pose_frame + pose
        position = _VEC3(9, x, 17, y, 25, z) if x and y and z else doubles(x, y, z)
        if qx and qy and qz and qw:
            orientation = _QUAT(9, qx, 17, qy, 25, qz, 33, qw)
        elif not qx and not qy and qz and qw:  # a yaw-only rotation (the estimate's)
            orientation = _YAW(25, qz, 33, qw)
        else:
            orientation = doubles(qx, qy, qz, qw)
        p_len, q_len = bytes((len(position),)), bytes((len(orientation),))  # <= 27 and <= 36 bytes
        pose_body = b"".join((b"\x0a", p_len, position, b"\x12", q_len, orientation))
        return (
            b"".join((stamp, self._tf_frames, b"\x22", p_len, position, b"\x2a", q_len, orientation)),
            b"".join((stamp, self._pose_frame, b"\x1a", bytes((len(pose_body),)), pose_body)),
        )


def frame_transforms(transforms: list[bytes]) -> bytes:
    """A ``FrameTransforms`` message of the given ``FrameTransform`` bodies, in order."""
    return b"".join([field(b"\x0a", t) for t in transforms])


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )
