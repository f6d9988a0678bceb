"""Per-tick ground-station compute: decode navdata -> estimator -> supervisor -> controller -> PCMD.

Run: ``.venv/bin/python bench/bench_tick.py [--seconds 50]``.

The cea2012 mission is flown in closed loop against the simplified model without any transport:
each 30 ms control tick the plant is stepped (6 x 5 ms) and, when a 15 Hz demo navdata packet is
due, the drone's packet is encoded (the drone's work: not timed). What is timed, per tick, is the
ground station's work as in the runner: decode the navdata datagram (when one arrived), the Kalman
filter step with the mocap pose, the failsafe supervisor, the trajectory controller (FSM + cascade),
and the REF + PCMD datagram encode. Prints p50 / p99 / max per tick (target p99 < 1 ms) and the
ratio against two baselines measured in the same run: the navdata decode alone and the AT encode
alone. Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ardrone_proto.at import AtEncoder, Pcmd, Ref  # noqa: E402
from ardrone_proto.constants import ArdroneState, CtrlState  # noqa: E402
from ardrone_proto.navdata import Demo, decode_navdata, encode_demo_packet  # noqa: E402
from groundstation.benchmark import resolve_profile  # noqa: E402
from groundstation.control.controller import TrajectoryController  # noqa: E402
from groundstation.estimation import Estimator, StateEstimate  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.mocap import Pose  # noqa: E402
from groundstation.safety import Action, Health, Supervisor  # noqa: E402
from sim_backend.models.common import VehicleInput  # noqa: E402
from sim_backend.models.simplified import SimplifiedModel, load_simplified_params  # noqa: E402

MISSION = shipped_file("missions", "cea2012")
PHYSICS_DT = 0.005
# CPU time of this thread: on a shared machine, wall time per tick mostly measures preemption by
# the neighbours (a 30 us tick "taking" 8 ms). ``--wall`` measures wall time instead.
CLOCK = time.thread_time_ns
STATE = ArdroneState.FLY | ArdroneState.COMMAND | ArdroneState.NAVDATA_DEMO


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def closed_loop(seconds: float) -> tuple[list[float], list[float], list[float], int, bool]:
    """Per-tick times (ns) of the ground station, of the decode alone and of the encode alone."""
    mission = load_mission(MISSION)
    profile, _ = resolve_profile(mission.controller)
    design = load_simplified_params(mission.design_model_path())
    period = profile.control_period_s
    plant = SimplifiedModel(design, seed=1)
    plant.reset(x_m=mission.start[0], y_m=mission.start[1], z_m=mission.altitude_m)
    estimator = Estimator(design, profile.estimator, period, *mission.start)
    controller = TrajectoryController(mission, profile, design)
    controller.reset(0.0)
    supervisor = Supervisor(mission.safety)
    encoder = AtEncoder()
    ref = Ref(takeoff=True)
    steps_per_tick = round(period / PHYSICS_DT)
    navdata_period = 13 * PHYSICS_DT  # demo mode: 200 Hz / 13
    next_navdata = 0.0
    sequence = 1
    pitch = roll = 0.0
    tick_ns: list[float] = []
    decode_ns: list[float] = []
    encode_ns: list[float] = []
    navdata_t: float | None = None
    prev: StateEstimate | None = None
    state = STATE
    battery = 100.0
    done = False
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
        t0 = CLOCK()
        velocity = None
        yaw = 0.0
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
        est = prev = estimator.step(now, pitch, roll, (pose.x_m, pose.y_m), velocity, yaw)
        out = controller.step(now, est, yaw)
        if decision.action is Action.CONTINUE:
            pcmd = Pcmd.progressive(roll=-out.roll, pitch=out.pitch, gaz=0.0, yaw=0.0)
        else:
            pcmd = Pcmd.hover()
        encoder.encode([ref, pcmd])
        tick_ns.append(CLOCK() - t0)

        # --- the baselines, on the same inputs ---
        if datagram is not None:
            t1 = CLOCK()
            decode_navdata(datagram)
            decode_ns.append(CLOCK() - t1)
        t2 = CLOCK()
        encoder.encode([ref, pcmd])
        encode_ns.append(CLOCK() - t2)

        pitch, roll = (out.pitch, out.roll) if decision.action is Action.CONTINUE else (0.0, 0.0)
        if out.done:
            done = True
            break
    return tick_ns, decode_ns, encode_ns, len(tick_ns), done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=80.0, help="at most this much simulated time")
    ap.add_argument("--wall", action="store_true", help="time with the wall clock (perf_counter)")
    a = ap.parse_args(argv)
    global CLOCK
    if a.wall:
        CLOCK = time.perf_counter_ns
    print(f"clock: {'wall (perf_counter)' if a.wall else 'thread CPU time'}")
    tick, dec, enc, n, done = closed_loop(a.seconds)
    p50, p99 = pct(tick, 0.5), pct(tick, 0.99)
    d50, e50 = statistics.median(dec), statistics.median(enc)
    print(
        f"{n} control ticks (mission {'completed' if done else 'not completed'}), {len(dec)} navdata packets"
    )
    print(f"{'stage':40s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>8s}")
    rows = (
        ("ground-station tick (all stages)", tick),
        ("baseline: navdata decode", dec),
        ("baseline: AT encode", enc),
    )
    for label, v in rows:
        print(f"{label:40s} {pct(v, 0.5) / 1e3:8.1f} {pct(v, 0.99) / 1e3:8.1f} {max(v) / 1e3:8.1f}")
    print(f"RATIO tick_p50_vs_navdata_decode {p50 / d50:.2f}")
    print(f"RATIO tick_p50_vs_at_encode {p50 / e50:.2f}")
    print(f"tick p99 {p99 / 1e3:.0f} us   target p99 < 1 ms: {'OK' if p99 < 1e6 else 'MISSED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
