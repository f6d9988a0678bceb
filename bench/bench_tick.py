"""Per-tick ground-station compute: decode navdata -> supervisor -> estimator (+ delay prediction)
-> controller -> PCMD, quiet and beside a lockstep benchmark flight.

Run: ``.venv/bin/python bench/bench_tick.py [--seconds 80] [--load 1] [--rt]``.

The cea2012 mission is flown in closed loop against the simplified model without any transport:
each 30 ms control tick the plant is stepped (6 x 5 ms) and, when a 15 Hz demo navdata packet is
due, the drone's packet is encoded (the drone's work: not timed). What is timed, per tick, is the
ground station's work as in the runner: decode the navdata datagram (when one arrived), the
failsafe supervisor, the Kalman filter step with the mocap pose and its prediction over the link's
AT delay (``ahead``, the benchmark's assumed delay), the trajectory controller (FSM + cascade),
and the REF + PCMD datagram encode. Each tick is timed with the thread's CPU clock and with the
wall clock (``perf_counter``): on a shared machine the wall figure also counts preemption.

Four closed loops in one run, on the same inputs: the tick with the ground station's estimator
and, as the baseline, the same tick with the previous estimator (``bench/baseline_estimator.py``,
filterpy-based), each quiet and then *loaded*: ``--load`` processes each flying lockstep benchmark
flights (``groundstation.benchmark.run_episode``, cea2012 high_speed, full protocol stack) in a
loop beside the measurement; they are killed at the end. Prints p50 / p99 / max per tick (target:
p99 < 1 ms, quiet and loaded), the estimator stage alone, and ratios baseline / current and
loaded / quiet. ``--rt`` runs the measuring thread at SCHED_FIFO priority when the system allows
it (the wall figure then mostly excludes preemption). Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from baseline_estimator import BaselineEstimator  # noqa: E402

from ardrone_proto.at import AtEncoder, Pcmd, Ref  # noqa: E402
from ardrone_proto.constants import ArdroneState, CtrlState  # noqa: E402
from ardrone_proto.navdata import Demo, decode_navdata, encode_demo_packet  # noqa: E402
from groundstation.benchmark import EpisodeSpec, resolve_profile  # noqa: E402
from groundstation.control.controller import TrajectoryController  # noqa: E402
from groundstation.estimation import Estimator, StateEstimate  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.mocap import Pose  # noqa: E402
from groundstation.safety import Action, Health, Supervisor  # noqa: E402
from sim_backend.models.common import VehicleInput  # noqa: E402
from sim_backend.models.simplified import SimplifiedModel, load_simplified_params  # noqa: E402
from sim_backend.shipped import shipped_file  # noqa: E402

MISSION = shipped_file("missions", "cea2012")
PHYSICS_DT = 0.005
STATE = ArdroneState.FLY | ArdroneState.COMMAND | ArdroneState.NAVDATA_DEMO
CPU = time.thread_time_ns
WALL = time.perf_counter_ns

# The load: lockstep benchmark flights through the whole stack, one after the other, until killed.
LOAD_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[1])
from groundstation.benchmark import EpisodeSpec, run_episode
case = EpisodeSpec(case="load", controller="high_speed")
seed = 1
while True:
    run_episode(case, seed)
    print("flight", seed, flush=True)
    seed += 1
"""


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


@dataclass
class Timings:
    tick_cpu: list[float] = field(default_factory=list)
    tick_wall: list[float] = field(default_factory=list)
    est_cpu: list[float] = field(default_factory=list)
    decode_cpu: list[float] = field(default_factory=list)
    encode_cpu: list[float] = field(default_factory=list)
    ticks: int = 0
    done: bool = False


def closed_loop(seconds: float, make_estimator: Callable[..., Any]) -> Timings:
    """One closed-loop flight, timing the ground station's share of each control tick."""
    mission = load_mission(MISSION)
    profile, _ = resolve_profile(mission.controller)
    design = load_simplified_params(mission.design_model_path())
    period = profile.control_period_s
    delays = EpisodeSpec(case="tick").assumed_delay_s  # what the benchmark's runner propagates over
    plant = SimplifiedModel(design, seed=1)
    plant.reset(x_m=mission.start[0], y_m=mission.start[1], z_m=mission.altitude_m)
    estimator = make_estimator(design, profile.estimator, period, *mission.start)
    estimator.set_delays(*delays)
    controller = TrajectoryController(mission, profile, design)
    controller.link_delay_s = sum(delays)
    controller.reset(0.0)
    supervisor = Supervisor(mission.safety)
    encoder = AtEncoder()
    ref = Ref(takeoff=True)
    steps_per_tick = round(period / PHYSICS_DT)
    navdata_period = 13 * PHYSICS_DT  # demo mode: 200 Hz / 13
    next_navdata = 0.0
    sequence = 1
    pitch = roll = 0.0
    out_t = Timings()
    navdata_t: float | None = None
    prev: StateEstimate | None = None
    state = STATE
    battery = 100.0
    yaw = 0.0
    for k in range(round(seconds / period)):
        now = k * period
        # --- the drone's side (not timed) ---
        for _ in range(steps_per_tick):
            plant.step(PHYSICS_DT, VehicleInput(pitch=pitch, roll=roll, gaz=0.0))
        datagram = None
        if now >= next_navdata:
            next_navdata += navdata_period * math.ceil((now - next_navdata + 1e-12) / navdata_period)
            s = plant.sensors()
            demo = Demo(
                flight_state=CtrlState.FLYING,
                battery_percent=round(s.battery_percent),
                theta_rad=s.theta_rad,
                phi_rad=-s.phi_rad,  # SDK senses on the wire
                psi_rad=-s.psi_rad,
                altitude_m=s.altitude_m,
                vx_mps=s.vx_body_mps,
                vy_mps=-s.vy_body_mps,
                vz_mps=s.vz_mps,
            )
            datagram = encode_demo_packet(int(state), sequence, demo)
            sequence += 1
        truth = plant.truth()
        pose = Pose(now, truth.x_m, truth.y_m, truth.z_m, 0.0, 0.0, 0.0, 1.0, True)

        # --- the ground station's tick (timed) ---
        w0, c0 = WALL(), CPU()
        velocity = None
        if datagram is not None:
            nav = decode_navdata(datagram)
            navdata_t = now
            state = nav.state
            if nav.demo is not None:
                velocity = (nav.demo.vx_mps, -nav.demo.vy_mps)
                battery = float(nav.demo.battery_percent)
                yaw = -nav.demo.psi_rad
        # The prediction before this tick's correction, as the runner passes it (the jump gate).
        position = (prev.x_m, prev.y_m, pose.z_m) if prev is not None else None
        decision = supervisor.update(
            now,
            Health(
                navdata_time_s=navdata_t,
                state=state,
                battery_percent=battery,
                mocap_pose=pose,
                position_m=position,
            ),
        )
        e0 = CPU()
        prev = estimator.step(now, pitch, roll, (pose.x_m, pose.y_m), velocity, yaw)
        ahead = estimator.ahead(yaw)
        e1 = CPU()
        out = controller.step(now, ahead, yaw)
        if decision.action is Action.CONTINUE:
            pcmd = Pcmd.progressive(roll=-out.roll, pitch=out.pitch, gaz=0.0, yaw=0.0)
        else:
            pcmd = Pcmd.hover()
        encoder.encode([ref, pcmd])
        c1, w1 = CPU(), WALL()
        out_t.tick_cpu.append(c1 - c0)
        out_t.tick_wall.append(w1 - w0)
        out_t.est_cpu.append(e1 - e0)

        # --- the decode and encode alone, on the same inputs (scale references) ---
        if datagram is not None:
            t1 = CPU()
            decode_navdata(datagram)
            out_t.decode_cpu.append(CPU() - t1)
        t2 = CPU()
        encoder.encode([ref, pcmd])
        out_t.encode_cpu.append(CPU() - t2)

        pitch, roll = (out.pitch, out.roll) if decision.action is Action.CONTINUE else (0.0, 0.0)
        out_t.ticks += 1
        if out.done:
            out_t.done = True
            break
    return out_t


def start_load(n: int) -> list[subprocess.Popen[str]]:
    procs = []
    for _ in range(n):
        procs.append(
            subprocess.Popen(
                [sys.executable, "-c", LOAD_SCRIPT, str(ROOT)],
                cwd=ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                text=True,
            )
        )
    return procs


def wait_flying(procs: list[subprocess.Popen[str]], timeout_s: float = 120.0) -> int:
    """Wait until each load process finished its first flight (imports done, flying steadily)."""
    deadline = time.monotonic() + timeout_s
    flying = 0
    for p in procs:
        assert p.stdout is not None
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            if line.startswith("flight"):
                flying += 1
                break
            if not line and p.poll() is not None:
                break
    return flying


def stop_load(procs: list[subprocess.Popen[str]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=10)


def try_realtime() -> str:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (AttributeError, OSError) as exc:
        return f"SCHED_FIFO refused ({exc}): normal priority"
    return "SCHED_FIFO priority 10"


def row(label: str, v: list[float]) -> str:
    return f"{label:44s} {pct(v, 0.5) / 1e3:8.1f} {pct(v, 0.99) / 1e3:8.1f} {max(v) / 1e3:8.1f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seconds", type=float, default=80.0, help="at most this much simulated time per loop")
    ap.add_argument("--load", type=int, default=1, help="benchmark-flight processes beside the loaded runs")
    ap.add_argument("--rt", action="store_true", help="measure at SCHED_FIFO priority if allowed")
    a = ap.parse_args(argv)
    if not a.seconds > 0.0:
        print("error: --seconds: expected a positive number", file=sys.stderr)
        return 2
    if a.load < 1:
        print("error: --load: expected at least 1 process", file=sys.stderr)
        return 2
    print(f"priority: {try_realtime() if a.rt else 'normal'}")
    kinds: tuple[tuple[str, Callable[..., Any]], ...] = (
        ("current", Estimator),
        ("baseline", BaselineEstimator),
    )
    results: dict[tuple[str, str], Timings] = {}
    for kind, make in kinds:
        results["quiet", kind] = closed_loop(a.seconds, make)
    procs = start_load(a.load)
    try:
        flying = wait_flying(procs)
        if flying < a.load:
            print(f"error: only {flying} of {a.load} load processes started flying", file=sys.stderr)
            return 1
        for kind, make in kinds:
            results["loaded", kind] = closed_loop(a.seconds, make)
        still = sum(p.poll() is None for p in procs)
    finally:
        stop_load(procs)
    print(f"load: {a.load} lockstep benchmark flight process(es), {still} still flying at the end")
    any_t = results["quiet", "current"]
    print(
        f"{any_t.ticks} control ticks per loop (mission {'completed' if any_t.done else 'not completed'}),"
        f" {len(any_t.decode_cpu)} navdata packets"
    )
    print(f"{'stage':44s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>8s}")
    for cond in ("quiet", "loaded"):
        for kind, _ in kinds:
            t = results[cond, kind]
            print(row(f"{cond:6s} tick, {kind} estimator, CPU", t.tick_cpu))
            print(row(f"{cond:6s} tick, {kind} estimator, wall", t.tick_wall))
            print(row(f"{cond:6s} estimator step+ahead, {kind}, CPU", t.est_cpu))
        t = results[cond, "current"]
        print(row(f"{cond:6s} navdata decode alone, CPU", t.decode_cpu))
        print(row(f"{cond:6s} AT encode alone, CPU", t.encode_cpu))

    def ratio(name: str, num: list[float], den: list[float], q: float) -> None:
        print(f"RATIO {name} {pct(num, q) / pct(den, q):.2f}")

    for cond in ("quiet", "loaded"):
        cur, base = results[cond, "current"], results[cond, "baseline"]
        for q, name in ((0.5, "p50"), (0.99, "p99")):
            ratio(f"{cond}_tick_cpu_{name}_baseline_over_current", base.tick_cpu, cur.tick_cpu, q)
            ratio(f"{cond}_tick_wall_{name}_baseline_over_current", base.tick_wall, cur.tick_wall, q)
        ratio(f"{cond}_estimator_p50_baseline_over_current", base.est_cpu, cur.est_cpu, 0.5)
    quiet, loaded = results["quiet", "current"], results["loaded", "current"]
    for q, name in ((0.5, "p50"), (0.99, "p99")):
        ratio(f"tick_cpu_{name}_loaded_over_quiet", loaded.tick_cpu, quiet.tick_cpu, q)
    for cond in ("quiet", "loaded"):
        cur = results[cond, "current"]
        p99c, p99w = pct(cur.tick_cpu, 0.99), pct(cur.tick_wall, 0.99)
        verdict = "OK" if p99c < 1e6 else "MISSED"
        print(f"{cond} tick p99 {p99c / 1e3:.0f} us CPU ({p99w / 1e3:.0f} us wall): < 1 ms (CPU) {verdict}")
    result: dict[str, float] = {}
    for cond in ("quiet", "loaded"):
        cur = results[cond, "current"]
        for q, name in ((0.5, "p50"), (0.99, "p99")):
            result[f"tick_{name}_us_{cond}"] = round(pct(cur.tick_cpu, q) / 1e3, 1)
            result[f"tick_wall_{name}_us_{cond}"] = round(pct(cur.tick_wall, q) / 1e3, 1)
    print("RESULT " + json.dumps(result))  # bench/run_all.py's contract
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
