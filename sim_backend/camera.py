"""The emulator's synthetic camera: what the drone's front or bottom camera would see, in H.264.

A room (``CameraScene``: a textured floor with 1 m tiles, four walls, a ceiling, the mission's
checkpoints painted on the floor as numbered discs and a few ArUco fiducial markers on the walls and
the floor) is ray-cast from the emulated pose with numpy (one ray per pixel, intersected with the
room's six planes) and sampled from one texture atlas with ``cv2.remap``. The picture is encoded
like the drone's live stream (``shared/reference/ardrone-protocol.md`` section 5): H.264 Baseline,
640x360 (coded 640x368, cropped), one slice, an IDR every ``gop`` frames with SPS + PPS in front of
it and P frames in between, by libx264 through PyAV, at the rate of ``video:codec_fps``.

Cameras (AR.Drone 2.0): the front camera looks along body +x with a 92 degree diagonal field of
view; the bottom camera looks down (body -z) with 64 degrees, the image's top towards the nose.
``video:video_channel`` 0 = front, 1 = bottom. The attitude is the ZYX (yaw, pitch, roll) rotation
the fake Motive reports for the same truth state, so the camera agrees with motion capture.

Rendering and encoding cost a few milliseconds per frame: :class:`CameraSource` runs them in a worker
**process** (a child interpreter, :func:`worker_main`), so the emulator's 200 Hz navdata loop never
waits on them (no shared GIL).
The server thread samples the pose when a frame is due, sends it to the worker and picks the encoded
access unit up a few milliseconds later; every TCP client's :class:`CameraSession` frames those
access units in PaVE with its own stream byte position. A new client, or one whose backlog
overflowed, waits for an IDR and asks the worker for one at once (libx264 ``forced-idr``), so it is
never served a P frame whose reference it did not get.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import pickle
import struct
import subprocess
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ardrone_proto.pave import PaveCodec, PaveFrameType, PaveHeader, encode_pave_frame
from sim_backend.video import (
    NAL_IDR_SLICE,
    NAL_PPS,
    NAL_SLICE,
    NAL_SPS,
    START_CODE,
    FrameSlot,
    VideoConfig,
    VideoSession,
    VideoSource,
)

if TYPE_CHECKING:
    from sim_backend.emulator import Emulator

__all__ = [
    "CAMERA_BOTTOM",
    "CAMERA_FRONT",
    "CameraPose",
    "CameraRenderer",
    "CameraScene",
    "CameraSession",
    "CameraSlot",
    "CameraSource",
    "EncodedFrame",
    "H264Encoder",
    "camera_available",
    "split_annexb",
    "worker_main",
]

logger = logging.getLogger(__name__)

CAMERA_FRONT = 0  # video:video_channel values on the AR.Drone 2.0
CAMERA_BOTTOM = 1
FRONT_FOV_DIAG_DEG = 92.0
BOTTOM_FOV_DIAG_DEG = 64.0
CAMERA_MIN_HEIGHT_M = 0.08  # a landed drone's cameras are this far above the floor
CAMERA_NICE = 10  # the worker's niceness (CFS weight about a tenth of the navdata loop's)
_MAX_INFLIGHT = 2  # frames sent to the worker and not back yet; more would only add latency
_RESULT_POLL_S = 0.002  # how soon the server looks again for a frame in the worker


def camera_available() -> bool:
    """PyAV with libx264 and OpenCV are importable (else the emulator serves the grey stream)."""
    try:
        import av
        import cv2  # noqa: F401
    except ImportError:
        return False
    return "libx264" in av.codecs_available


# --- the scene ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraScene:
    """The room the camera sees (world frame, metres). Defaults: the CEA 2012 route's room."""

    x_min_m: float = -8.0
    x_max_m: float = 14.0
    y_min_m: float = -7.0
    y_max_m: float = 7.0
    height_m: float = 4.0
    # The CEA 2012 route's checkpoints (groundstation/configs/missions/cea2012.yaml).
    checkpoints: tuple[tuple[float, float], ...] = (
        (0.0, 0.0),
        (12.0, 0.0),
        (12.0, 5.0),
        (7.0, -5.0),
        (-1.0, 4.0),
        (-6.0, -5.0),
        (-2.0, 0.0),
    )
    # Floor markers: (ArUco 4x4 id, x, y, side m); wall markers: (id, wall, along m, height m, side m)
    # with wall one of "x_min", "x_max", "y_min", "y_max" and ``along`` the other horizontal axis.
    floor_markers: tuple[tuple[int, float, float, float], ...] = (
        (0, 0.0, -0.6, 0.4),
        (1, 2.0, 0.0, 0.4),
        (2, 6.0, 2.0, 0.5),
    )
    wall_markers: tuple[tuple[int, str, float, float, float], ...] = (
        (10, "x_max", 0.0, 1.0, 0.8),
        (11, "x_max", 4.0, 1.2, 0.8),
        (12, "y_max", 3.0, 1.0, 0.8),
        (13, "y_min", 5.0, 1.0, 0.8),
        (14, "x_min", -2.0, 1.0, 0.8),
    )
    pixels_per_m: int = 64
    seed: int = 7

    def __post_init__(self) -> None:
        for name in ("x_min_m", "x_max_m", "y_min_m", "y_max_m", "height_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: expected a finite number, got {getattr(self, name)!r}")
        if not (self.x_max_m - self.x_min_m >= 1.0 and self.y_max_m - self.y_min_m >= 1.0):
            raise ValueError("room: expected at least 1 m between x_min/x_max and y_min/y_max")
        if not self.height_m >= 1.0:
            raise ValueError(f"height_m: expected >= 1, got {self.height_m}")
        if not 8 <= self.pixels_per_m <= 256:
            raise ValueError(f"pixels_per_m: expected 8..256, got {self.pixels_per_m}")
        for marker in self.wall_markers:
            if marker[1] not in ("x_min", "x_max", "y_min", "y_max"):
                raise ValueError(f"wall_markers: wall must be x_min/x_max/y_min/y_max, got {marker[1]!r}")


@dataclass(frozen=True)
class CameraPose:
    """The drone's pose (world frame, z up; radians) when a frame is taken."""

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0


def _rotation_zyx(roll: float, pitch: float, yaw: float) -> npt.NDArray[np.float64]:
    """World-from-body rotation R = Rz(yaw) Ry(pitch) Rx(roll) (the fake Motive's quaternion)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    out: npt.NDArray[np.float64] = rz @ ry @ rx
    return out


# Body-from-camera rotations; camera axes: x right in the image, y down, z along the optical axis.
_BODY_FROM_FRONT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_BODY_FROM_BOTTOM = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class CameraRenderer:
    """Ray-cast the room from a pose; deterministic (the textures come from ``scene.seed``)."""

    def __init__(
        self, scene: CameraScene | None = None, width: int = 640, height: int = 360, scale: float = 0.5
    ) -> None:
        import cv2

        if not 0.1 <= scale <= 1.0:
            raise ValueError(f"scale: expected 0.1..1, got {scale}")
        self._cv2 = cv2
        self.scene = s = scene if scene is not None else CameraScene()
        self.width, self.height = width, height
        # Drawn at ``scale`` of the size, then resized: 4x fewer texels at 0.5, for a picture that
        # the 1 Mbit/s encoder softens anyway.
        self._rw, self._rh = max(16, round(width * scale)), max(16, round(height * scale))
        ppm = s.pixels_per_m
        self._ppm = ppm
        lx, ly, lz = s.x_max_m - s.x_min_m, s.y_max_m - s.y_min_m, s.height_m
        self._size = {
            "floor": (round(lx * ppm), round(ly * ppm)),
            "ceiling": (round(lx * ppm), round(ly * ppm)),
            "x_min": (round(ly * ppm), round(lz * ppm)),
            "x_max": (round(ly * ppm), round(lz * ppm)),
            "y_min": (round(lx * ppm), round(lz * ppm)),
            "y_max": (round(lx * ppm), round(lz * ppm)),
        }
        self._row0: dict[str, int] = {}
        row = 0
        for name, (_, h) in self._size.items():
            self._row0[name] = row
            row += h
        atlas_w = max(w for w, _ in self._size.values())
        self.atlas = np.zeros((row, atlas_w, 3), np.uint8)
        rng = np.random.default_rng(s.seed)
        for name, (w, h) in self._size.items():
            tex = self._texture(name, w, h, rng)
            self.atlas[self._row0[name] : self._row0[name] + h, :w] = tex
        self._k: dict[int, npt.NDArray[np.float64]] = {
            CAMERA_FRONT: self._intrinsics(FRONT_FOV_DIAG_DEG),
            CAMERA_BOTTOM: self._intrinsics(BOTTOM_FOV_DIAG_DEG),
        }

    def _intrinsics(self, fov_diag_deg: float) -> npt.NDArray[np.float64]:
        w, h = self._rw, self._rh
        f = math.hypot(w, h) / 2.0 / math.tan(math.radians(fov_diag_deg) / 2.0)
        return np.array([[f, 0.0, w / 2.0], [0.0, f, h / 2.0], [0.0, 0.0, 1.0]])

    # --- textures ---------------------------------------------------------------------------------

    def _aruco(self, marker_id: int, side_px: int) -> npt.NDArray[np.uint8]:
        cv2 = self._cv2
        dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
        inner = max(12, round(side_px * 0.75))
        img = np.full((side_px, side_px), 255, np.uint8)  # a white quiet zone around the marker
        marker = cv2.aruco.generateImageMarker(dictionary, marker_id, inner)
        o = (side_px - inner) // 2
        img[o : o + inner, o : o + inner] = marker
        return np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), np.uint8)

    def _paste(self, tex: npt.NDArray[np.uint8], img: npt.NDArray[np.uint8], cx: float, cy: float) -> None:
        h, w = img.shape[:2]
        x0, y0 = round(cx - w / 2), round(cy - h / 2)
        x1, y1 = max(x0, 0), max(y0, 0)
        x2, y2 = min(x0 + w, tex.shape[1]), min(y0 + h, tex.shape[0])
        if x2 > x1 and y2 > y1:
            tex[y1:y2, x1:x2] = img[y1 - y0 : y2 - y0, x1 - x0 : x2 - x0]

    def _texture(self, name: str, w: int, h: int, rng: np.random.Generator) -> npt.NDArray[np.uint8]:
        cv2, s, ppm = self._cv2, self.scene, self._ppm
        noise = rng.normal(0.0, 9.0, (h, w, 1))
        if name == "floor":
            # Texture column = (x - x_min) * ppm, row = (y_max - y) * ppm (seen from above, +x right).
            xs = s.x_min_m + (np.arange(w) + 0.5) / ppm
            ys = s.y_max_m - (np.arange(h) + 0.5) / ppm
            tile = (np.floor(xs)[None, :] + np.floor(ys)[:, None]) % 2
            base = np.where(tile[..., None] > 0, [150, 165, 175], [95, 110, 125]).astype(np.float64)
            tex = np.clip(base + noise, 0, 255).astype(np.uint8)
            for k in range(math.ceil(s.x_min_m), math.floor(s.x_max_m) + 1):
                col = round((k - s.x_min_m) * ppm)
                cv2.line(tex, (col, 0), (col, h - 1), (60, 60, 60), 1)
            for k in range(math.ceil(s.y_min_m), math.floor(s.y_max_m) + 1):
                row = round((s.y_max_m - k) * ppm)
                cv2.line(tex, (0, row), (w - 1, row), (60, 60, 60), 1)
            for i, (cx, cy) in enumerate(s.checkpoints):
                c = (round((cx - s.x_min_m) * ppm), round((s.y_max_m - cy) * ppm))
                cv2.circle(tex, c, round(0.45 * ppm), (40, 40, 220), -1, cv2.LINE_AA)
                cv2.circle(tex, c, round(0.3 * ppm), (240, 240, 240), -1, cv2.LINE_AA)
                cv2.putText(
                    tex, str(i), (c[0] - ppm // 8, c[1] + ppm // 8), cv2.FONT_HERSHEY_SIMPLEX,
                    ppm / 64.0, (20, 20, 20), max(1, ppm // 24), cv2.LINE_AA,
                )  # fmt: skip
            for marker_id, mx, my, side in s.floor_markers:
                img = self._aruco(marker_id, round(side * ppm))
                self._paste(tex, img, (mx - s.x_min_m) * ppm, (s.y_max_m - my) * ppm)
            return tex
        if name == "ceiling":
            tex = np.clip(np.full((h, w, 3), 215.0) + noise * 0.5, 0, 255).astype(np.uint8)
            for gx in np.arange(s.x_min_m + 2.0, s.x_max_m, 4.0):
                for gy in np.arange(s.y_min_m + 2.0, s.y_max_m, 4.0):
                    c = (round((gx - s.x_min_m) * ppm), round((s.y_max_m - gy) * ppm))
                    cv2.rectangle(
                        tex, (c[0] - ppm, c[1] - ppm // 4), (c[0] + ppm, c[1] + ppm // 4), (255, 255, 250), -1
                    )
            return tex
        # Walls: column = distance along the wall as seen from inside the room (left to right),
        # row = (height - z) * ppm (top of the wall at row 0).
        hues = {
            "x_min": (70, 140, 90),
            "x_max": (150, 110, 60),
            "y_min": (80, 120, 170),
            "y_max": (140, 80, 130),
        }
        base = np.array(hues[name], np.float64)
        cols = np.arange(w)
        stripes = ((cols // (ppm // 2)) % 2)[None, :, None] * 18.0
        shade = np.linspace(25.0, -25.0, h)[:, None, None]
        tex = np.clip(base + stripes + shade + noise, 0, 255).astype(np.uint8)
        skirting = round(0.15 * ppm)
        tex[h - skirting :] = (45, 45, 45)
        for marker_id, wall, along, z, side in s.wall_markers:
            if wall == name:
                self._paste(
                    tex, self._aruco(marker_id, round(side * ppm)), self._wall_column(name, along),
                    (s.height_m - z) * ppm,
                )  # fmt: skip
        return tex

    def _wall_column(self, wall: str, along_m: float) -> float:
        """Texture column of a point on ``wall`` at ``along_m`` (y for x walls, x for y walls)."""
        s, ppm = self.scene, self._ppm
        if wall == "x_max":  # seen looking +x: +y (left) is on the left of the picture
            return (s.y_max_m - along_m) * ppm
        if wall == "x_min":  # looking -x: -y on the left
            return (along_m - s.y_min_m) * ppm
        if wall == "y_max":  # looking +y: -x on the left
            return (along_m - s.x_min_m) * ppm
        return (s.x_max_m - along_m) * ppm  # y_min, looking -y: +x on the left

    # --- rendering --------------------------------------------------------------------------------

    def _face_to_world(self, face: str) -> npt.NDArray[np.float64]:
        """3x3 matrix taking texture (column, row, 1) of ``face`` to the world point (x, y, z)."""
        s, k = self.scene, 1.0 / self._ppm
        xn, xx, yn, yx, h = s.x_min_m, s.x_max_m, s.y_min_m, s.y_max_m, s.height_m
        # columns: d(world)/d(column), d(world)/d(row), world at texel (0, 0)
        cols = {
            "floor": ((k, 0, 0), (0, -k, 0), (xn, yx, 0.0)),
            "ceiling": ((k, 0, 0), (0, -k, 0), (xn, yx, h)),
            "x_max": ((0, -k, 0), (0, 0, -k), (xx, yx, h)),
            "x_min": ((0, k, 0), (0, 0, -k), (xn, yn, h)),
            "y_max": ((k, 0, 0), (0, 0, -k), (xn, yx, h)),
            "y_min": ((-k, 0, 0), (0, 0, -k), (xx, yn, h)),
        }[face]
        return np.array(cols, np.float64).T

    def render(self, pose: CameraPose, camera: int = CAMERA_FRONT) -> npt.NDArray[np.uint8]:
        """The BGR picture (height x width x 3) of ``camera`` (0 front, 1 bottom) at ``pose``.

        Each face of the room is a plane: its texture maps to the picture by a homography
        (``cv2.warpPerspective``), drawn inside the face's outline clipped to the space in front
        of the camera. The camera is inside a convex room, so the drawn faces never overlap.
        """
        cv2, s = self._cv2, self.scene
        eps = 1e-3
        origin = np.array(
            [
                min(max(pose.x_m, s.x_min_m + eps), s.x_max_m - eps),
                min(max(pose.y_m, s.y_min_m + eps), s.y_max_m - eps),
                min(max(pose.z_m + CAMERA_MIN_HEIGHT_M, CAMERA_MIN_HEIGHT_M), s.height_m - eps),
            ]
        )
        body = _BODY_FROM_BOTTOM if camera == CAMERA_BOTTOM else _BODY_FROM_FRONT
        cam_from_world = (_rotation_zyx(pose.roll_rad, pose.pitch_rad, pose.yaw_rad) @ body).T
        intrinsics = self._k[CAMERA_BOTTOM if camera == CAMERA_BOTTOM else CAMERA_FRONT]
        w, h = self._rw, self._rh
        canvas = np.zeros((h, w, 3), np.uint8)
        for face, (tw, th) in self._size.items():
            m = self._face_to_world(face)
            m[:, 2] -= origin
            m = cam_from_world @ m  # texture (c, r, 1) -> camera coordinates
            corners = [m @ np.array([c, r, 1.0]) for c, r in ((0, 0), (tw, 0), (tw, th), (0, th))]
            poly = _clip_near(corners, 0.02)
            if len(poly) < 3:
                continue
            pts = _clip_rect(np.array([(intrinsics @ p)[:2] / p[2] for p in poly]), w, h)
            if len(pts) < 3:
                continue
            x0, y0 = max(int(np.floor(pts[:, 0].min())), 0), max(int(np.floor(pts[:, 1].min())), 0)
            x1, y1 = min(int(np.ceil(pts[:, 0].max())) + 1, w), min(int(np.ceil(pts[:, 1].max())) + 1, h)
            if x1 <= x0 or y1 <= y0:
                continue
            shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
            homography = shift @ intrinsics @ m
            tex = self.atlas[self._row0[face] : self._row0[face] + th, :tw]
            warped = cv2.warpPerspective(
                tex, homography, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
            )
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            outline = np.round((pts - [x0, y0]) * 16.0).astype(np.int32)
            cv2.fillPoly(mask, [outline], 255, cv2.LINE_8, 4)  # 4 fractional bits
            cv2.copyTo(warped, mask, canvas[y0:y1, x0:x1])
        if (w, h) != (self.width, self.height):
            canvas = cv2.resize(canvas, (self.width, self.height), interpolation=cv2.INTER_LINEAR)
        return np.asarray(canvas, np.uint8)


def _clip_rect(pts: npt.NDArray[np.float64], w: int, h: int) -> npt.NDArray[np.float64]:
    """Sutherland-Hodgman: a projected outline cut to the picture (plus a pixel of margin)."""
    poly = [p for p in pts]
    for axis, bound, keep_above in (
        (0, -1.0, True),
        (0, w + 1.0, False),
        (1, -1.0, True),
        (1, h + 1.0, False),
    ):
        out: list[npt.NDArray[np.float64]] = []
        n = len(poly)
        for i in range(n):
            a, b = poly[i], poly[(i + 1) % n]
            a_in = a[axis] >= bound if keep_above else a[axis] <= bound
            b_in = b[axis] >= bound if keep_above else b[axis] <= bound
            if a_in:
                out.append(a)
            if a_in != b_in:
                t = (bound - a[axis]) / (b[axis] - a[axis])
                out.append(a + t * (b - a))
        poly = out
        if not poly:
            break
    return np.array(poly) if poly else np.zeros((0, 2))


def _clip_near(poly: list[npt.NDArray[np.float64]], near: float) -> list[npt.NDArray[np.float64]]:
    """Sutherland-Hodgman: the part of a polygon (camera coordinates) with z >= ``near``."""
    out: list[npt.NDArray[np.float64]] = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        a_in, b_in = a[2] >= near, b[2] >= near
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return out


# --- the encoder ----------------------------------------------------------------------------------


def split_annexb(data: bytes) -> list[bytes]:
    """The NAL units (without start codes) of an Annex-B byte string (3- or 4-byte start codes)."""
    units: list[bytes] = []
    i = data.find(b"\x00\x00\x01")
    while i >= 0:
        start = i + 3
        nxt = data.find(b"\x00\x00\x01", start)
        end = len(data) if nxt < 0 else nxt
        unit = data[start:end]
        if nxt >= 0 and unit.endswith(b"\x00"):
            unit = unit[:-1]  # the leading zero of the next 4-byte start code
        if unit:
            units.append(unit)
        i = nxt
    return units


@dataclass(frozen=True)
class EncodedFrame:
    """One access unit in the drone's layout: [SPS, PPS,] slices, each with a 4-byte start code."""

    data: bytes
    idr: bool
    header1_size: int  # SPS bytes with the start code (0 for a P frame)
    header2_size: int  # PPS bytes with the start code
    encode_s: float = 0.0


class H264Encoder:
    """libx264 through PyAV, set up like the drone: Baseline, one slice, fixed GOP, no B frames."""

    def __init__(self, width: int = 640, height: int = 360, fps: float = 30.0, gop: int = 15,
                 bitrate_kbps: int = 1000) -> None:  # fmt: skip
        self.width, self.height, self.gop = width, height, gop
        self.fps = fps
        self.bitrate_kbps = bitrate_kbps
        self._ctx: Any = None
        self._pts = 0
        self._open()

    def _open(self) -> None:
        import av

        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height, ctx.pix_fmt = self.width, self.height, "yuv420p"
        rate = Fraction(self.fps).limit_denominator(1001)
        ctx.time_base = 1 / rate
        ctx.framerate = rate
        ctx.bit_rate = self.bitrate_kbps * 1000
        g = self.gop
        ctx.options = {
            "preset": "ultrafast",
            "tune": "zerolatency",
            "profile": "baseline",
            "forced-idr": "1",
            "threads": "1",  # one slice per picture, as the drone sends
            "x264-params": (
                f"keyint={g}:min-keyint={g}:scenecut=0:bframes=0:ref=1:repeat-headers=1:"
                f"vbv-maxrate={self.bitrate_kbps}:vbv-bufsize={self.bitrate_kbps}"
            ),
        }
        self._ctx = ctx
        self._pts = 0

    def reconfigure(self, fps: float, bitrate_kbps: int) -> None:
        """A new frame rate or bitrate (``video:codec_fps``, ``video:bitrate``): a new encoder."""
        if fps != self.fps or bitrate_kbps != self.bitrate_kbps:
            self.close()
            self.fps, self.bitrate_kbps = fps, bitrate_kbps
            self._open()

    def encode(self, bgr: npt.NDArray[np.uint8], force_idr: bool = False) -> EncodedFrame:
        import av
        import cv2
        from av.video.frame import PictureType

        t0 = time.perf_counter()
        yuv: npt.NDArray[np.uint8] = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420), np.uint8)
        frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
        frame.pts = self._pts
        self._pts += 1
        if force_idr:
            frame.pict_type = PictureType.I
        data = b"".join(bytes(p) for p in self._ctx.encode(frame))  # zerolatency: no delay
        return self._layout(data, time.perf_counter() - t0)

    @staticmethod
    def _layout(data: bytes, encode_s: float) -> EncodedFrame:
        sps = pps = b""
        slices: list[bytes] = []
        idr = False
        for unit in split_annexb(data):
            kind = unit[0] & 0x1F
            if kind == NAL_SPS:
                sps = START_CODE + unit
            elif kind == NAL_PPS:
                pps = START_CODE + unit
            elif kind in (NAL_SLICE, NAL_IDR_SLICE):
                idr = idr or kind == NAL_IDR_SLICE
                slices.append(START_CODE + unit)
            # SEI (x264's version string) and AUDs are left out: the drone sends none.
        if not slices:
            raise RuntimeError("libx264 returned no slice for a frame")
        if idr and not (sps and pps):
            raise RuntimeError("libx264 returned an IDR picture without SPS/PPS")
        head = (sps + pps) if idr else b""
        return EncodedFrame(
            head + b"".join(slices), idr, len(sps) if idr else 0, len(pps) if idr else 0, encode_s
        )

    def close(self) -> None:
        self._ctx = None


# --- the worker process ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Request:
    frame_number: int
    timestamp_ms: int
    pose: CameraPose
    camera: int
    fps: float
    bitrate_kbps: int
    force_idr: bool


@dataclass(frozen=True)
class _Result:
    frame_number: int
    timestamp_ms: int
    camera: int
    frame: EncodedFrame
    render_s: float


def _write_message(stream: IO[bytes], obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(struct.pack("<I", len(data)) + data)
    stream.flush()


def _read_message(stream: IO[bytes]) -> object:
    head = stream.read(4)
    if len(head) < 4:
        raise EOFError("the camera pipe closed")
    (size,) = struct.unpack("<I", head)
    data = stream.read(size)
    if len(data) < size:
        raise EOFError("the camera pipe closed mid-message")
    return pickle.loads(data)


class _MessageReader:
    """Non-blocking reader of the worker's length-prefixed messages."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        os.set_blocking(fd, False)
        self._buf = bytearray()
        self.eof = False

    def read(self) -> list[object]:
        while True:
            try:
                chunk = os.read(self.fd, 1 << 20)
            except BlockingIOError:
                break
            except OSError:
                chunk = b""
            if not chunk:
                self.eof = True
                break
            self._buf += chunk
        out: list[object] = []
        buf = self._buf
        while len(buf) >= 4:
            (size,) = struct.unpack_from("<I", buf)
            if len(buf) < 4 + size:
                break
            out.append(pickle.loads(bytes(buf[4 : 4 + size])))  # our own child's bytes only
            del buf[: 4 + size]
        return out


def worker_main() -> None:
    """The camera worker process: render and encode what the parent asks for, until it goes away.

    Started by :class:`CameraSource` as ``python -c "...worker_main()"``; stdin carries the
    setup then one request per frame, stdout the results (length-prefixed pickles).
    """
    import cv2

    cv2.setNumThreads(1)  # one core for the camera; the emulator's loop has the other
    with contextlib.suppress(OSError):
        # Below the emulator's loop: on a busy machine the camera loses frames, navdata keeps time.
        os.nice(CAMERA_NICE)
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    try:
        setup = _read_message(stdin)
    except EOFError:
        return
    if not isinstance(setup, tuple) or len(setup) != 5:
        return
    scene: CameraScene = setup[0]
    width: int = setup[1]
    height: int = setup[2]
    gop: int = setup[3]
    fps: float = setup[4]
    renderer = CameraRenderer(scene, width, height)
    encoder = H264Encoder(width, height, fps, gop)
    _write_message(stdout, "ready")
    last: tuple[tuple[CameraPose, int], npt.NDArray[np.uint8]] | None = None
    while True:
        try:
            req = _read_message(stdin)
        except EOFError:
            return
        if not isinstance(req, _Request):
            return  # "stop"
        encoder.reconfigure(req.fps, req.bitrate_kbps)
        t0 = time.perf_counter()
        if last is None or last[0] != (req.pose, req.camera):  # a drone standing still: same picture
            last = ((req.pose, req.camera), renderer.render(req.pose, req.camera))
        image = last[1]
        render_s = time.perf_counter() - t0
        frame = encoder.encode(image, req.force_idr)
        try:
            _write_message(stdout, _Result(req.frame_number, req.timestamp_ms, req.camera, frame, render_s))
        except (BrokenPipeError, OSError):
            return


# --- the source and the per-client sessions -------------------------------------------------------


@dataclass(frozen=True)
class CameraSlot(FrameSlot):
    """A frame of the camera: its number, PaVE timestamp and the encoded access unit."""

    frame: EncodedFrame | None = None
    camera: int = CAMERA_FRONT


@dataclass
class CameraStats:
    requested: int = 0
    encoded: int = 0
    skipped: int = 0  # frame times with the worker still busy (or not started yet)
    forced_idr: int = 0
    render_s: deque[float] = field(default_factory=lambda: deque(maxlen=300))
    encode_s: deque[float] = field(default_factory=lambda: deque(maxlen=300))


class CameraSource(VideoSource):
    """The synthetic camera as a :class:`~sim_backend.video.VideoSource` (see the module docstring).

    ``due(now)`` takes the pose for each frame time that came (the server thread calls it after the
    emulator advanced to ``now``) and returns the frames the worker has finished since.
    """

    def __init__(self, config: VideoConfig | None = None, emulator: Emulator | None = None,
                 scene: CameraScene | None = None, *, start_timeout_s: float = 60.0) -> None:  # fmt: skip
        super().__init__(config)
        self.emulator = emulator
        self.scene = scene if scene is not None else CameraScene()
        self.stats = CameraStats()
        self.start_timeout_s = start_timeout_s
        self._proc: subprocess.Popen[bytes] | None = None
        self._reader: _MessageReader | None = None
        self._pending: list[FrameSlot] = []  # frames collected by wait_ready
        self._ready = False
        self._inflight = 0
        self._force_idr = False
        self._fps = self.config.fps
        self._store_version = -1
        self._store_fps: str | None = None
        self._camera = CAMERA_FRONT
        self._bitrate_kbps = 1000
        self._epoch0: float | None = None
        self._last_poll = 0.0
        self._failed = False
        self._started_at = 0.0

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self, now: float) -> None:
        super().start(now)
        if self._epoch0 is None:
            self._epoch0 = now
        if self._proc is None and not self._failed:
            # A plain child interpreter (not multiprocessing): no fork of a threaded process and no
            # re-import of the caller's __main__; it runs this very checkout's code.
            root = str(Path(__file__).resolve().parent.parent)
            env = dict(os.environ)
            env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
            env.setdefault("OPENBLAS_NUM_THREADS", "1")
            proc = subprocess.Popen(
                [sys.executable, "-c", "from sim_backend.camera import worker_main; worker_main()"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env=env,
                close_fds=True,
            )
            assert proc.stdin is not None and proc.stdout is not None
            self._proc = proc
            self._reader = _MessageReader(proc.stdout.fileno())
            self._ready = False
            self._inflight = 0
            self._started_at = time.monotonic()
            cfg = self.config
            self._send((self.scene, cfg.display_width, cfg.display_height, cfg.gop, self._fps))

    def _send(self, obj: object) -> bool:
        proc = self._proc
        if proc is None or proc.stdin is None:
            return False
        try:
            _write_message(proc.stdin, obj)
        except (BrokenPipeError, OSError, ValueError):
            return False
        return True

    def close(self) -> None:
        """Stop the worker (joined, killed if it does not stop)."""
        proc = self._proc
        self._proc = None
        self._reader = None
        self._ready = False
        if proc is None:
            return
        self._send_to(proc, "stop")
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        try:
            proc.wait(2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(2.0)

    @staticmethod
    def _send_to(proc: subprocess.Popen[bytes], obj: object) -> None:
        if proc.stdin is not None:
            with contextlib.suppress(OSError, ValueError):
                _write_message(proc.stdin, obj)

    @property
    def ready(self) -> bool:
        """The worker is up and encoding."""
        return self._ready

    def wait_ready(self, timeout_s: float = 60.0) -> bool:
        """Block until the worker has started (tests and benchmarks; the server never waits)."""
        deadline = time.monotonic() + timeout_s
        while not self._ready and time.monotonic() < deadline and self._proc is not None:
            self._pending.extend(self._collect(time.monotonic()))
            time.sleep(0.02)
        return self._ready

    # --- the camera clock ---------------------------------------------------------------------

    def request_keyframe(self) -> None:
        """The next frame taken is an IDR (a client joined or lost frames)."""
        self._force_idr = True

    def _settings(self) -> None:
        emu = self.emulator
        if emu is None:
            return
        store = emu.firmware.store
        if store.version == self._store_version:
            return
        self._store_version = store.version
        try:
            self._camera = CAMERA_BOTTOM if int(store.get("video:video_channel")) == 1 else CAMERA_FRONT
            fps_text = store.get("video:codec_fps")
            if self._store_fps is None:
                self._store_fps = fps_text  # the configured rate stands until codec_fps changes
            elif fps_text != self._store_fps:
                self._store_fps = fps_text
                self._set_fps(float(min(max(int(fps_text), 1), 60)))
            self._bitrate_kbps = min(max(int(store.get("video:bitrate")), 100), 20000)
        except (KeyError, ValueError):
            pass

    def _set_fps(self, fps: float) -> None:
        if fps == self._fps or self._epoch is None:
            return
        # Keep the frame numbers going: the next frame is due when it was, then at the new rate.
        next_t = self._epoch + self._next / self._fps
        self._fps = fps
        self._epoch = next_t - self._next / fps

    def _pose(self) -> CameraPose:
        emu = self.emulator
        if emu is None:
            return CameraPose()
        t = emu.truth()
        return CameraPose(t.x_m, t.y_m, t.z_m, t.roll_rad, t.pitch_rad, t.yaw_rad)

    def due(self, now: float) -> list[FrameSlot]:
        if self._failed:  # no camera any more: the grey stream keeps the clients fed
            return super().due(now)
        self.start(now)
        assert self._epoch is not None and self._epoch0 is not None
        self._last_poll = now
        self._settings()
        last = math.floor((now - self._epoch) * self._fps + 1e-9)
        if last >= self._next:
            self.stats.skipped += last - self._next  # a stalled loop does not replay the past
            self._next = last + 1
            if self._ready and self._inflight < _MAX_INFLIGHT:
                ts = round((self._epoch + last / self._fps - self._epoch0) * 1000.0) & 0xFFFFFFFF
                req = _Request(last, ts, self._pose(), self._camera, self._fps, self._bitrate_kbps,
                               self._force_idr)  # fmt: skip
                if not self._send(req):
                    self._worker_failed("the camera worker went away")
                    return []
                self._inflight += 1
                self.stats.requested += 1
                if self._force_idr:
                    self.stats.forced_idr += 1
                self._force_idr = False
            else:
                self.stats.skipped += 1
        return self._collect(now)

    def _collect(self, now: float) -> list[FrameSlot]:
        out, self._pending = self._pending, []
        reader, proc = self._reader, self._proc
        if reader is None or proc is None:
            return out
        for msg in reader.read():
            if msg == "ready":
                self._ready = True
                self._force_idr = True  # the encoder's first frame is an IDR anyway
            elif isinstance(msg, _Result):
                self._inflight = max(0, self._inflight - 1)
                self.stats.encoded += 1
                self.stats.render_s.append(msg.render_s)
                self.stats.encode_s.append(msg.frame.encode_s)
                out.append(CameraSlot(msg.frame_number, msg.timestamp_ms, msg.frame, msg.camera))
        if reader.eof or proc.poll() is not None:
            self._worker_failed(f"the camera worker exited (code {proc.poll()})")
        elif not self._ready and time.monotonic() - self._started_at > self.start_timeout_s:
            self._worker_failed(f"the camera worker did not start within {self.start_timeout_s} s")
        return out

    def _worker_failed(self, why: str) -> None:
        logger.error("%s; serving the grey stream instead", why)
        self._failed = True
        self._inflight = 0
        self.close()

    def get_timer(self) -> float:
        if self._epoch is None:
            return math.inf
        nxt = self._epoch + self._next / self._fps
        if self._inflight or (self._proc is not None and not self._ready):
            nxt = min(nxt, self._last_poll + _RESULT_POLL_S)  # a frame is in the worker
        return nxt

    @property
    def fps(self) -> float:
        return self._fps

    def session(self) -> VideoSession:
        return CameraSession(self)


class CameraSession(VideoSession):
    """One client's PaVE framing of the camera's access units (waits for an IDR to start)."""

    def __init__(self, source: CameraSource) -> None:
        super().__init__(source.config, source.h264)
        self.source = source
        self._need_idr = True
        self._grey = False
        self.skipped = 0  # frames not sent while waiting for an IDR
        source.request_keyframe()

    def restart_gop(self) -> None:
        self._need_idr = True
        self.source.request_keyframe()

    def next_is_idr(self) -> bool:
        return self._need_idr

    def encode(self, slot: FrameSlot) -> bytes:
        """The PaVE frame for ``slot``, or ``b""`` while this client waits for an IDR."""
        if not isinstance(slot, CameraSlot) or slot.frame is None:
            # The camera's worker failed and the source fell back to the grey stream: restart
            # with its IDR (a new SPS), then its P frames.
            if not self._grey:
                self._grey = True
                self._gop_pos = 0
            return super().encode(slot)
        enc = slot.frame
        if self._need_idr and not enc.idr:
            self.skipped += 1
            return b""
        self._need_idr = False
        cfg = self.config
        header = PaveHeader(
            payload_size=len(enc.data),
            frame_number=slot.frame_number & 0xFFFFFFFF,
            timestamp=slot.timestamp_ms,
            frame_type=PaveFrameType.IDR_FRAME if enc.idr else PaveFrameType.P_FRAME,
            video_codec=PaveCodec.MPEG4_AVC,
            header_size=cfg.header_size,
            encoded_width=cfg.encoded_width,
            encoded_height=cfg.encoded_height,
            display_width=cfg.display_width,
            display_height=cfg.display_height,
            stream_byte_position_lw=self._position & 0xFFFFFFFF,
            stream_byte_position_uw=(self._position >> 32) & 0xFFFFFFFF,
            stream_id=cfg.stream_id,
            header1_size=enc.header1_size,
            header2_size=enc.header2_size,
            advertised_size=len(enc.data),
            extra=self._extra,
        )
        self._position += len(enc.data) - enc.header1_size - enc.header2_size
        self.frames += 1
        return encode_pave_frame(header, enc.data)
