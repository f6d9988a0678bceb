"""Qualisys timing: libmotioncapture (``source: motioncapture``, ``system: qualisys``) vs ``qtm-rt``
(``source: qtm``), both reading the same fake QTM (``sim_backend.qtm``) at 100 Hz on loopback.

Run: ``.venv/bin/python bench/bench_mocap_sources.py [--seconds 5]``.

The fake QTM streams a body whose x position (metres) is the server's send time in seconds since
the start of the run, so each pose carries the moment its frame left the server whatever the path
(libmotioncapture exposes no timestamp). Per path it prints the latency from the server's send to
the pose's receipt stamp (p50 / p95 / max, ms; the stamp is taken in the worker or the qtm-rt
callback, so it excludes the runner's polling), the delivery delay to the runner's ``poll`` (ms,
what the control loop actually waits), the jitter of the receipt stamps (std of the inter-arrival,
ms), the share of frames delivered, and the ratios of the libmotioncapture numbers to the qtm-rt
ones measured in the same run. Nothing is asserted (not a test). The server runs in a thread of
this process; the qtm-rt client also runs in this process (as in the ground station), the
libmotioncapture client in its worker process.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from groundstation.mocap import MocapConfig  # noqa: E402
from groundstation.mocap_sources import MotionCaptureSource, QtmSource  # noqa: E402
from sim_backend.motive import TruthPose  # noqa: E402
from sim_backend.qtm import QtmConfig, QtmServer  # noqa: E402

RATE_HZ = 100.0


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def measure(kind: str, seconds: float) -> dict[str, float]:
    start = time.monotonic()
    stop = threading.Event()
    with QtmServer(QtmConfig(port=0, rate_hz=RATE_HZ)) as server:

        def truth(now: float) -> list[TruthPose | None]:
            return [TruthPose(now, now - start, 0.0, 1.0)]

        def serve() -> None:
            while not stop.is_set():
                server.serve_for(0.05, truth)

        thread = threading.Thread(target=serve, daemon=True)
        thread.start()
        source: QtmSource | MotionCaptureSource
        if kind == "qtm-rt":
            source = QtmSource(MocapConfig(source="qtm", command_port=server.port, axis_convention="z_up"))
        else:
            config = MocapConfig(
                source="motioncapture",
                system="qualisys",
                command_port=server.port - 1,
                axis_convention="z_up",
            )
            source = MotionCaptureSource(config)
        latency: list[float] = []
        delivery: list[float] = []
        stamps: list[float] = []
        try:
            source.open()
            warm_until = time.monotonic() + 1.0  # connection set-up is not steady state
            end = warm_until + seconds
            while time.monotonic() < end:
                now = time.monotonic()
                for pose in source.poll(now):
                    if pose.t_rx < warm_until:
                        continue
                    sent = start + pose.x_m
                    latency.append(pose.t_rx - sent)
                    delivery.append(now - sent)
                    stamps.append(pose.t_rx)
                time.sleep(0.002)  # the runner polls mocap at least every 2 ms
        finally:
            source.close()
            stop.set()
            thread.join(timeout=5)
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    return {
        "frames": len(latency),
        "delivered": len(latency) / (seconds * RATE_HZ),
        "lat_p50_ms": 1e3 * _percentile(latency, 0.5),
        "lat_p95_ms": 1e3 * _percentile(latency, 0.95),
        "lat_max_ms": 1e3 * max(latency),
        "poll_p50_ms": 1e3 * _percentile(delivery, 0.5),
        "poll_p95_ms": 1e3 * _percentile(delivery, 0.95),
        "jitter_ms": 1e3 * statistics.pstdev(gaps) if len(gaps) > 1 else float("nan"),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="steady-state seconds per path")
    args = parser.parse_args()
    if not args.seconds > 0:
        parser.error("--seconds: must be > 0")
    results = {kind: measure(kind, args.seconds) for kind in ("qtm-rt", "libmotioncapture")}
    keys = list(results["qtm-rt"])
    print(f"{'metric':<14}" + "".join(f"{k:>18}" for k in results) + f"{'lmc / qtm-rt':>15}")
    for key in keys:
        a, b = results["qtm-rt"][key], results["libmotioncapture"][key]
        ratio = b / a if a else float("nan")
        print(f"{key:<14}{a:>18.3f}{b:>18.3f}{ratio:>15.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
