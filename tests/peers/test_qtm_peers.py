"""The fake QTM real-time server (``sim_backend.qtm``) served to two independent Qualisys clients:
``qtm-rt`` (Qualisys' asyncio SDK, through :class:`groundstation.mocap_sources.QtmSource`) and
``motioncapture`` (libmotioncapture's Qualisys backend, the Qualisys C++ SDK, through
:class:`MotionCaptureSource` with ``system: qualisys``). Loopback only, ephemeral TCP port."""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence

import pytest

from groundstation.mocap import MocapConfig, Pose
from groundstation.mocap_sources import MotionCaptureSource, QtmSource
from sim_backend.motive import TruthPose
from sim_backend.qtm import QtmConfig, QtmServer

pytestmark = [pytest.mark.peer, pytest.mark.timeout(90)]

TRUTH = TruthPose.from_euler(0.0, 1.25, -0.5, 0.8, 0.2, -0.1, 0.3)  # a rotation about every axis


def _serve(server: QtmServer, truth_fn: Callable[[float], Sequence[TruthPose | None]]) -> Iterator[None]:
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            server.serve_for(0.05, truth_fn)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5)


def _collect(source: QtmSource | MotionCaptureSource, want: int, budget_s: float = 20.0) -> list[Pose]:
    poses: list[Pose] = []
    deadline = time.monotonic() + budget_s
    while len(poses) < want and time.monotonic() < deadline:
        poses.extend(source.poll(time.monotonic()))
        time.sleep(0.01)
    return poses


def _check(pose: Pose) -> None:
    assert pose.valid
    assert (pose.x_m, pose.y_m, pose.z_m) == pytest.approx((TRUTH.x, TRUTH.y, TRUTH.z), abs=1e-5)
    q = (pose.qx, pose.qy, pose.qz, pose.qw)
    want = (TRUTH.qx, TRUTH.qy, TRUTH.qz, TRUTH.qw)
    dot = abs(sum(a * b for a, b in zip(q, want, strict=True)))
    assert dot == pytest.approx(1.0, abs=1e-5)  # the same rotation (q and -q are equal)


def _tracked_for(server: QtmServer, frames: int) -> Callable[[float], Sequence[TruthPose | None]]:
    """The body is tracked for the first ``frames`` frames streamed to clients, then lost (NaN)."""
    return lambda now: [TRUTH if server.frames_sent < frames else None]


def test_qtm_rt_streams_6d_with_qtm_timestamps_and_nan_as_lost() -> None:
    pytest.importorskip("qtm_rt")
    with QtmServer(QtmConfig(port=0)) as server:
        gen = _serve(server, _tracked_for(server, 120))
        next(gen)
        source = QtmSource(MocapConfig(source="qtm", command_port=server.port, axis_convention="z_up"))
        try:
            source.open()
            poses = _collect(source, 250)
        finally:
            source.close()
            next(gen, None)
        assert server.sessions[0].commands[:3] == [
            "version 1.25",
            "getparameters 6d",
            "streamframes allframes 6d",
        ]
    assert len(poses) >= 250, source.counters
    valid = [p for p in poses if p.valid]
    lost = [p for p in poses if not p.valid]
    assert 0 < len(valid) <= 120 and lost, "the run must see the body tracked, then lost"
    _check(valid[-1])
    assert all(math.isnan(p.x_m) for p in lost)  # a NaN body is "no measurement", never a zero pose
    # QTM's own timestamps (the server's monotonic microseconds) come through, before receipt.
    for p in valid:
        assert p.source_time_s is not None and p.source_time_s <= p.t_rx + 1e-6
    assert source.counters.invalid == len(lost)


def test_libmotioncapture_qualisys_reads_the_fake_qtm() -> None:
    pytest.importorskip("motioncapture")
    with QtmServer(QtmConfig(port=0)) as server:
        gen = _serve(server, _tracked_for(server, 100))
        next(gen)
        # libmotioncapture takes QTM's base port and connects to base + 1 (little endian).
        config = MocapConfig(
            source="motioncapture", system="qualisys", command_port=server.port - 1, axis_convention="z_up"
        )
        source = MotionCaptureSource(config)
        try:
            source.open()
            poses = _collect(source, 50)
            deadline = time.monotonic() + 20.0
            while source.counters.ignored < 50 and time.monotonic() < deadline:
                poses.extend(source.poll(time.monotonic()))  # frames keep coming, without the body
                time.sleep(0.01)
        finally:
            source.close()
            next(gen, None)
        commands = server.sessions[0].commands
    assert commands[0] == "Version 1.19" and "GetParameters 6D" in commands
    assert any(c.startswith("StreamFrames AllFrames UDP:") for c in commands)
    assert len(poses) >= 50, source.counters
    _check(poses[-1])
    assert all(p.source_time_s is None for p in poses)  # libmotioncapture exposes no timestamp
    # No tracking flag: a lost body produces no pose at all (loss is staleness only): 50 frames
    # without it arrived, and every pose is one of the (at most 100) frames that had it.
    assert source.counters.ignored >= 50
    assert all(p.valid for p in poses) and len(poses) <= 100


def test_qtm_source_refuses_clearly_when_nothing_listens() -> None:
    pytest.importorskip("qtm_rt")
    from groundstation.errors import UserError

    with socket.socket() as probe:  # a port that was free a moment ago: nothing listens there
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    source = QtmSource(MocapConfig(source="qtm", command_port=port), connect_timeout_s=1.0)
    with pytest.raises(UserError, match=r"mocap\.host"):
        source.open()
