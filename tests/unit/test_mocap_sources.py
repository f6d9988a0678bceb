"""Units of ``groundstation.mocap_sources``: config validation, QTM rotation conversion, the worker
record pipe (fed by hand, no library), and the dispatch of ``open_mocap``."""

from __future__ import annotations

import math
import os
import struct

import pytest

from groundstation.mocap import MocapConfig, open_mocap
from groundstation.mocap_sources import MotionCaptureSource, QtmSource, rotation_matrix_to_quaternion
from sim_backend.motive import TruthPose
from sim_backend.qtm import quaternion_to_matrix


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"source": "motioncapture"}, "system"),
        (
            {"source": "motioncapture", "system": "vicon", "rigid_body_name": None, "rigid_body_id": 3},
            "rigid_body_name",
        ),
        ({"source": "qtm", "rigid_body_name": None, "rigid_body_id": 3}, "rigid_body_name"),
    ],
)
def test_config_errors_name_the_key(kwargs: dict[str, object], key: str) -> None:
    with pytest.raises(ValueError, match=key):
        MocapConfig(**kwargs)  # type: ignore[arg-type]


def test_open_mocap_dispatches_without_io() -> None:
    assert isinstance(open_mocap(MocapConfig(source="motioncapture", system="vrpn")), MotionCaptureSource)
    assert isinstance(open_mocap(MocapConfig(source="qtm")), QtmSource)


@pytest.mark.parametrize(
    ("roll", "pitch", "yaw"), [(0, 0, 0), (0.2, -0.1, 0.3), (3.0, 0.4, -2.5), (0, 1.5, 0)]
)
def test_qtm_rotation_matrix_round_trip(roll: float, pitch: float, yaw: float) -> None:
    pose = TruthPose.from_euler(0, 0, 0, 0, roll, pitch, yaw)
    q = rotation_matrix_to_quaternion(quaternion_to_matrix(pose.qx, pose.qy, pose.qz, pose.qw))
    dot = abs(sum(a * b for a, b in zip(q, (pose.qx, pose.qy, pose.qz, pose.qw), strict=True)))
    assert dot == pytest.approx(1.0, abs=1e-9)


def test_worker_records_become_poses_with_the_runner_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    source = MotionCaptureSource(
        MocapConfig(source="motioncapture", system="optitrack", axis_convention="y_up")
    )
    read, write = os.pipe()
    os.set_blocking(read, False)

    class _Stdout:
        def fileno(self) -> int:
            return read

    class _Proc:
        stdout = _Stdout()

        def wait(self, timeout: float) -> int:
            return 0

    source._proc = _Proc()  # type: ignore[assignment]
    record = struct.Struct("<dQ3d4d")
    import time

    mono = time.monotonic()
    os.write(write, record.pack(mono - 0.5, 1, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0))
    os.write(write, record.pack(mono - 0.4, 2, *(math.nan,) * 7))  # body absent from the frame
    half = record.pack(mono - 0.3, 3, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)
    os.write(write, half[:20])  # a record split across reads waits for its rest
    poses = source.poll(100.0)
    assert len(poses) == 1
    assert poses[0].t_rx == pytest.approx(100.0 - 0.5, abs=0.05)  # shifted onto the runner's clock
    assert (poses[0].x_m, poses[0].y_m, poses[0].z_m) == pytest.approx((1.0, -3.0, 2.0))  # Y-up in
    assert source.counters.ignored == 1
    os.write(write, half[20:])
    os.close(write)
    assert len(source.poll(100.0)) == 1
    assert source.poll(100.0) == [] and source.worker_exit == 0  # EOF: the worker has gone
    os.close(read)
    source._proc = None
