"""Motion-capture sources beyond NatNet: libmotioncapture (Vicon, Qualisys, VRPN, OptiTrack) and
Qualisys natively through ``qtm-rt``.

Both are :class:`groundstation.mocap.MocapClient` s (``open()``, non-blocking ``poll(now)``,
``close()``), so the runner treats their poses exactly like NatNet's: the same staleness gate
(``safety.mocap_stale_s``), plausibility gates (speed, attitude, jump) and loss watchdog apply.

``source: motioncapture`` (:class:`MotionCaptureSource`)
    PyPI ``motioncapture`` (IMRCLab libmotioncapture, what crazyswarm2 uses) exposes only
    ``connect(type, cfg)``, a **blocking** ``waitForNextFrame()`` with no timeout, and
    ``rigidBodies`` (name -> position, rotation), with **no timestamp and no tracking-valid flag**.
    It omits untracked bodies, so **loss shows up as staleness only** (no invalid pose is ever
    produced). A call blocked in ``waitForNextFrame`` cannot be interrupted, and a Python thread
    still inside it when the interpreter exits aborts the process (``terminate called without an
    active exception``, measured). The library therefore runs in a child process (this module's
    ``_worker``) whose loop is the reader thread: it stamps every frame with ``CLOCK_MONOTONIC``
    (system-wide on Linux) the moment ``waitForNextFrame`` returns and writes a fixed-size record
    to a pipe; :meth:`MotionCaptureSource.poll` reads the pipe without blocking and maps the stamp
    to the runner's clock. ``close()`` kills the child; the child also dies with its parent
    (``PR_SET_PDEATHSIG``).

``source: qtm`` (:class:`QtmSource`)
    PyPI ``qtm-rt`` (Qualisys' asyncio SDK) in a thread running its own event loop: TCP to the
    little-endian port (22223), ``GetParameters 6D`` for the body names, ``StreamFrames AllFrames
    6D``. Each packet carries QTM's own timestamp (microseconds, kept in ``source_time_s``); an
    untracked body arrives as NaN, which becomes an invalid pose (a real tracking flag, unlike
    libmotioncapture). Positions are millimetres on the wire; the pose is in metres.

Timing of the two Qualisys paths against the same fake QTM is measured by
``bench/bench_mocap_sources.py``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import ctypes
import dataclasses
import importlib.util
import json
import logging
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundstation.errors import UserError
from groundstation.mocap import MocapConfig, MocapCounters, Pose, convert_pose

__all__ = [
    "LIBMOTIONCAPTURE_SYSTEMS",
    "MotionCaptureSource",
    "QtmSource",
    "libmotioncapture_config",
    "rotation_matrix_to_quaternion",
]

LOG = logging.getLogger(__name__)

LIBMOTIONCAPTURE_SYSTEMS = ("vicon", "qualisys", "vrpn", "optitrack")

# One frame of the tracked body from the worker: receipt time (CLOCK_MONOTONIC, s), frame count,
# position (x, y, z, m), rotation (qx, qy, qz, qw).
_RECORD = struct.Struct("<dQ3d4d")
# A frame where the body was absent (libmotioncapture omits untracked bodies): time, count, NaNs.
_MAX_BUFFER = 1 << 20


def libmotioncapture_config(config: MocapConfig) -> tuple[str, dict[str, str]]:
    """``(type, cfg)`` for ``motioncapture.connect`` from a mission's ``mocap:`` section."""
    system = config.system
    if system is None:
        raise ValueError("system: source motioncapture needs system: vicon|qualisys|vrpn|optitrack")
    host = config.host or config.server_ip
    cfg: dict[str, str] = {"hostname": host}
    if system == "optitrack":
        # libmotioncapture's own NatNet client: it sends CONNECT/MODELDEF to port_command and binds
        # the DataPort that SERVERINFO advertises; interface_ip is where it joins multicast.
        cfg["port_command"] = str(config.command_port)
        cfg["interface_ip"] = config.local_ip
    elif system == "qualisys":
        cfg["port"] = str(config.command_port)  # the QTM base port (22222); it connects to base+1
    return system, cfg


def _require(module: str, package: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise UserError(f"mocap.source: needs the Python package {package!r} (pip install {package})")


def _die_with_parent(parent: int) -> None:
    """In the worker: get SIGTERM when the ground station dies (Linux ``prctl(PR_SET_PDEATHSIG)``),
    set here rather than in a ``preexec_fn`` (unsafe in a threaded parent); a parent that died
    before the call is caught by the ``getppid`` check."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG = 1
    if os.getppid() != parent:
        raise SystemExit(0)


@dataclass
class MotionCaptureSource:
    """libmotioncapture in a child process (see the module docstring). Constructing does no I/O."""

    config: MocapConfig
    python: str = sys.executable
    counters: MocapCounters = field(default_factory=MocapCounters)

    def __post_init__(self) -> None:
        self.system, self.connect_cfg = libmotioncapture_config(self.config)
        if not self.config.rigid_body_name:
            raise ValueError("rigid_body_name: libmotioncapture names bodies; give rigid_body_name")
        # libmotioncapture already gives metres for every system: only the axes are converted.
        self._frame = dataclasses.replace(self.config, units="m")
        self._proc: subprocess.Popen[bytes] | None = None
        self._buffer = b""
        self.worker_exit: int | None = None  # the child's exit status once it has died

    def open(self) -> None:
        if self._proc is not None:
            return
        _require("motioncapture", "motioncapture")
        args = [
            self.python,
            "-m",
            "groundstation.mocap_sources",
            "--system",
            self.system,
            "--cfg",
            json.dumps(self.connect_cfg),
            "--body",
            str(self.config.rigid_body_name),
            "--parent",
            str(os.getpid()),
        ]
        # The child imports this very package (a checkout or an installed copy), not another one.
        root = str(Path(__file__).resolve().parent.parent)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
        self._proc = subprocess.Popen(
            args,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=None,  # the worker's diagnostics go to our stderr
        )
        assert self._proc.stdout is not None
        os.set_blocking(self._proc.stdout.fileno(), False)

    def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        if proc.poll() is None:
            proc.kill()  # it may be blocked in waitForNextFrame forever: nothing gentler works
        proc.wait(timeout=5)
        if proc.stdout is not None:
            proc.stdout.close()

    def __enter__(self) -> MotionCaptureSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def fileno(self) -> int:
        """The pipe to wait on (``select``) for the next frame."""
        if self._proc is None or self._proc.stdout is None:
            raise RuntimeError("MotionCaptureSource is not open")
        return self._proc.stdout.fileno()

    def poll(self, now: float) -> list[Pose]:
        """Every frame the worker delivered since the last call; never blocks."""
        if self._proc is None or self._proc.stdout is None:
            raise RuntimeError("MotionCaptureSource is not open")
        fd = self._proc.stdout.fileno()
        while len(self._buffer) < _MAX_BUFFER:
            try:
                chunk = os.read(fd, 65536)
            except BlockingIOError:
                break
            if not chunk:  # EOF: the worker died (connection refused, server gone ...)
                if self.worker_exit is None:
                    self.worker_exit = self._proc.wait(timeout=5)
                    LOG.error("libmotioncapture worker exited with status %s", self.worker_exit)
                break
            self._buffer += chunk
        # The worker stamped with CLOCK_MONOTONIC; the runner's clock is monotonic with an origin.
        offset = now - time.monotonic()
        poses: list[Pose] = []
        n = len(self._buffer) // _RECORD.size
        for i in range(n):
            t_mono, _count, x, y, z, qx, qy, qz, qw = _RECORD.unpack_from(self._buffer, i * _RECORD.size)
            self.counters.received += 1
            if math.isnan(x):
                self.counters.ignored += 1  # a frame without our body (untracked: omitted)
                continue
            if not all(math.isfinite(v) for v in (x, y, z, qx, qy, qz, qw)):
                self.counters.bad += 1
                continue
            self.counters.poses += 1
            poses.append(convert_pose(self._frame, t_mono + offset, (x, y, z), (qx, qy, qz, qw), True, None))
        self._buffer = self._buffer[n * _RECORD.size :]
        return poses


def _worker(system: str, cfg: dict[str, str], body: str) -> int:
    """The child's loop: connect, then for every frame write one record (stamped at receipt)."""
    import motioncapture  # the C++ library lives only in the child

    out = sys.stdout.buffer
    try:
        mc = motioncapture.connect(system, cfg)
    except RuntimeError as exc:
        print(f"motioncapture: cannot connect to {system} {cfg}: {exc}", file=sys.stderr)
        return 1
    count = 0
    nan = math.nan
    while True:
        mc.waitForNextFrame()
        t_rx = time.monotonic()  # first thing after the frame arrived
        count += 1
        rb = mc.rigidBodies.get(body)
        if rb is None:
            record = _RECORD.pack(t_rx, count, nan, nan, nan, nan, nan, nan, nan)
        else:
            p, q = rb.position, rb.rotation
            record = _RECORD.pack(t_rx, count, float(p[0]), float(p[1]), float(p[2]), q.x, q.y, q.z, q.w)
        try:
            out.write(record)
            out.flush()
        except BrokenPipeError:
            return 0  # the ground station has gone


# --- Qualisys through qtm-rt ---------------------------------------------------------------------


def rotation_matrix_to_quaternion(m: tuple[float, ...] | list[float]) -> tuple[float, float, float, float]:
    """QTM's 6D rotation (9 floats, column-major as the RT protocol sends it) -> (x, y, z, w)."""
    # Column-major: element (row r, column c) is m[c * 3 + r].
    r00, r10, r20, r01, r11, r21, r02, r12, r22 = m
    trace = r00 + r11 + r22
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return (x, y, z, w)


def _body_names(xml_text: str) -> list[str]:
    """Body names in the order of QTM's ``GetParameters 6D`` XML (the order of the 6D data)."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml_text)
    return [(b.findtext("Name") or "") for b in root.iter("Body")]


@dataclass
class QtmSource:
    """Qualisys QTM through ``qtm-rt`` in a thread with its own asyncio loop (module docstring).

    ``host`` / ``command_port`` of the config are QTM's address and little-endian RT port (22223).
    """

    config: MocapConfig
    counters: MocapCounters = field(default_factory=MocapCounters)
    connect_timeout_s: float = 5.0

    def __post_init__(self) -> None:
        if not self.config.rigid_body_name:
            raise ValueError("rigid_body_name: QTM names bodies; give rigid_body_name")
        self._frame = dataclasses.replace(self.config, units="mm")  # QTM streams millimetres
        self._queue: deque[tuple[float, float, tuple[float, float, float], tuple[float, ...]]] = deque(
            maxlen=4096
        )
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._connected = threading.Event()
        self._stop: asyncio.Event | None = None
        self.error: str | None = None
        self.body_index: int | None = None

    def open(self) -> None:
        if self._thread is not None:
            return
        _require("qtm_rt", "qtm-rt")
        self._connected.clear()
        self._thread = threading.Thread(target=self._run, name="qtm-rt", daemon=True)
        self._thread.start()
        if not self._connected.wait(self.connect_timeout_s + 1.0) or self.error is not None:
            reason = self.error or "no answer"
            self.close()
            where = f"{self._host()}:{self.config.command_port}"
            raise UserError(f"mocap.host: cannot stream 6D from QTM at {where} ({reason})")

    def _host(self) -> str:
        return self.config.host or self.config.server_ip

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._main())
        except Exception as exc:
            self.error = self.error or f"{type(exc).__name__}: {exc}"
            LOG.error("qtm-rt thread failed: %s", self.error)
        finally:
            self._connected.set()
            loop.close()

    async def _main(self) -> None:
        import qtm_rt

        self._stop = asyncio.Event()
        conn = await qtm_rt.connect(
            self._host(), port=self.config.command_port, timeout=self.connect_timeout_s
        )
        if conn is None:
            self.error = "connection refused or version rejected"
            return
        try:
            xml = await conn.get_parameters(parameters=["6d"])
            names = _body_names(xml.decode("utf-8") if isinstance(xml, bytes) else str(xml))
            if self.config.rigid_body_name not in names:
                self.error = f"rigid_body_name: {self.config.rigid_body_name!r} not among QTM bodies {names}"
                return
            self.body_index = names.index(str(self.config.rigid_body_name))
            await conn.stream_frames(components=["6d"], on_packet=self._on_packet)
            self._connected.set()
            await self._stop.wait()
            with contextlib.suppress(Exception):
                await conn.stream_frames_stop()
        finally:
            conn.disconnect()

    def _on_packet(self, packet: Any) -> None:
        t_rx = time.monotonic()  # stamped in the callback, before any decoding
        try:
            _info, bodies = packet.get_6d()
            position, rotation = bodies[self.body_index]
            self._queue.append(
                (t_rx, packet.timestamp * 1e-6, (position.x, position.y, position.z), tuple(rotation.matrix))
            )
        except (IndexError, TypeError, struct.error, AttributeError):
            self.counters.bad += 1

    def close(self) -> None:
        loop, thread = self._loop, self._thread
        if loop is not None and self._stop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(self._stop.set)
        if thread is not None:
            thread.join(timeout=5.0)
        self._thread = None
        self._loop = None

    def __enter__(self) -> QtmSource:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def poll(self, now: float) -> list[Pose]:
        offset = now - time.monotonic()
        poses: list[Pose] = []
        while self._queue:
            t_rx, source_time, position, matrix = self._queue.popleft()
            self.counters.received += 1
            self.counters.poses += 1
            if not all(math.isfinite(v) for v in (*position, *matrix)):
                self.counters.invalid += 1  # QTM sends NaN for a body it does not track
                poses.append(
                    convert_pose(self._frame, t_rx + offset, (0, 0, 0), (0, 0, 0, 1), False, source_time)
                )
                continue
            quaternion = rotation_matrix_to_quaternion(matrix)
            poses.append(convert_pose(self._frame, t_rx + offset, position, quaternion, True, source_time))
        return poses


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="groundstation.mocap_sources", description="libmotioncapture worker"
    )
    parser.add_argument("--system", required=True, choices=LIBMOTIONCAPTURE_SYSTEMS)
    parser.add_argument("--cfg", required=True, help="JSON object of motioncapture.connect options")
    parser.add_argument("--body", required=True)
    parser.add_argument("--parent", type=int, help="the ground station's pid: exit when it dies")
    args = parser.parse_args(argv)
    if args.parent is not None:
        _die_with_parent(args.parent)
    cfg = json.loads(args.cfg)
    if not isinstance(cfg, dict):
        parser.error("--cfg: expected a JSON object")
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # a closed pipe ends the worker quietly
    return _worker(args.system, {str(k): str(v) for k, v in cfg.items()}, args.body)


if __name__ == "__main__":
    raise SystemExit(main())
