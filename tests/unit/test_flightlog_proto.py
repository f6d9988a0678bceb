"""The flight log's hand-written protobuf encoders give the bytes foxglove-sdk's ``encode()`` gives."""

from __future__ import annotations

import math
import random

import pytest
from foxglove import messages as fm

from groundstation.flightlog_proto import (
    PoseEncoder,
    StampEncoder,
    frame_transforms,
    rpy_quaternion,
    varint,
    yaw_quaternion,
)

# Values where proto3's rules bite: zero and negative zero left out, NaN / inf / tiny written.
_SPECIAL = (0.0, -0.0, math.nan, math.inf, -math.inf, 5e-324, -1.0, 1e300)


def _value(rng: random.Random) -> float:
    if rng.random() < 0.25:
        return rng.choice(_SPECIAL)
    return rng.uniform(-50.0, 50.0)


def _ns(rng: random.Random) -> int:
    kind = rng.random()
    if kind < 0.1:
        return rng.randrange(0, 1_000_000_000)  # no seconds field
    if kind < 0.2:
        return rng.randrange(1, 2**32) * 1_000_000_000  # no nanoseconds field
    return rng.randrange(0, 2**32) * 1_000_000_000 + rng.randrange(0, 1_000_000_000)


def _sdk(
    ns: int, parent: str, child: str, xyz: tuple[float, ...], q: tuple[float, ...]
) -> tuple[bytes, bytes]:
    stamp = fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)
    translation = fm.Vector3(x=xyz[0], y=xyz[1], z=xyz[2])
    rotation = fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
    tf = fm.FrameTransform(
        timestamp=stamp,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=translation,
        rotation=rotation,
    )
    pose = fm.PoseInFrame(
        timestamp=stamp, frame_id=parent, pose=fm.Pose(position=translation, orientation=rotation)
    )
    return fm.FrameTransforms(transforms=[tf]).encode(), pose.encode()


@pytest.mark.timeout(120)
def test_random_poses_encode_as_the_sdk_does() -> None:
    rng = random.Random(17)
    stamps = StampEncoder()
    encoders = {
        (p, c): PoseEncoder(p, c) for p in ("world", "") for c in ("drone_truth", "drone_estimate", "")
    }
    for i in range(3000):
        parent, child = rng.choice(list(encoders))
        ns = _ns(rng)
        xyz = (_value(rng), _value(rng), _value(rng))
        if i % 3 == 0:
            q = yaw_quaternion(rng.uniform(-4.0, 4.0))
        elif i % 3 == 1:
            q = rpy_quaternion(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-4.0, 4.0))
        else:
            q = (_value(rng), _value(rng), _value(rng), _value(rng))
        tf, pose = encoders[(parent, child)].encode(stamps(ns), *xyz, *q)
        want_tf, want_pose = _sdk(ns, parent, child, xyz, q)
        assert frame_transforms([tf]) == want_tf, (ns, parent, child, xyz, q)
        assert pose == want_pose, (ns, parent, child, xyz, q)


def test_several_transforms_in_one_message_match_the_sdk() -> None:
    rng = random.Random(3)
    stamps = StampEncoder()
    bodies: list[bytes] = []
    sdk: list[fm.FrameTransform] = []
    for child in ("drone_mocap", "drone_estimate", "drone_truth"):
        ns = _ns(rng)
        xyz = (_value(rng), _value(rng), 1.0)
        q = rpy_quaternion(0.01, -0.02, rng.uniform(-3.0, 3.0))
        bodies.append(PoseEncoder("world", child).encode(stamps(ns), *xyz, *q)[0])
        sdk.append(
            fm.FrameTransform(
                timestamp=fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000),
                parent_frame_id="world",
                child_frame_id=child,
                translation=fm.Vector3(x=xyz[0], y=xyz[1], z=xyz[2]),
                rotation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            )
        )
    assert frame_transforms(bodies) == fm.FrameTransforms(transforms=sdk).encode()
    assert frame_transforms([]) == fm.FrameTransforms(transforms=[]).encode() == b""


def test_stamp_encoder_reuses_only_the_same_time() -> None:
    stamps = StampEncoder()
    a = stamps(1_700_000_000_123_456_789)
    assert stamps(1_700_000_000_123_456_789) is a
    b = stamps(1_700_000_001_000_000_000)
    assert a != b
    assert b == fm.PoseInFrame(timestamp=fm.Timestamp(1_700_000_001, 0)).encode()


def test_varint() -> None:
    assert varint(0) == b"\x00"
    assert varint(127) == b"\x7f"
    assert varint(128) == b"\x80\x01"
    assert varint(300) == b"\xac\x02"
    assert varint(2**35) == b"\x80\x80\x80\x80\x80\x01"
    assert varint(-1) == b"\xff" * 9 + b"\x01"
