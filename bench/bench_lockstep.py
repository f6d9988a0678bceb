"""Lockstep flight speed: a whole cea2012 mission through the full stack, against bare physics.

Run: ``.venv/bin/python bench/bench_lockstep.py [--model simplified|physical] [--quick]``.

* real-time factor (simulated seconds / wall seconds) of a full flight in lockstep: FlightRunner,
  DroneLink, AT and navdata codecs, emulator with firmware, fake Motive and NatNet decoding;
  baseline = the bare physics loop of the same model (200 Hz ``step`` + ``sensors``) for the same
  simulated duration, measured in this run;
* how the cost grows with the navdata rate: demo (15 Hz, the runner's mode) versus full (200 Hz).
  The runner hard-codes ``navdata_mode="demo"``; this script flies full mode by overriding the
  runner's link configuration in a subclass (no option exposes it yet);
* how it grows with the mission length: cea2012 (56.9 m) versus the route flown forth and back
  (2x) and twice forth and back (4x). Each longer flight gets a mission timeout scaled with its
  length; a growth figure is printed only when both its flight and the 1x flight completed (a
  flight cut short by the timeout or a failsafe would compare against an unfinished flight).

Times are CPU seconds of this process (``time.process_time``): on a shared machine wall time
measures the neighbours. Prints ratios against the baselines; nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

# The checkout this script lives in, not whichever copy the venv has installed (imported first).
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ardrone_proto.link import LinkConfig  # noqa: E402
from groundstation.backends import LockstepBackend, SimOptions  # noqa: E402
from groundstation.benchmark import resolve_profile  # noqa: E402
from groundstation.mission import Mission, load_mission  # noqa: E402
from groundstation.runner import FlightRunner, RunnerOptions  # noqa: E402
from sim_backend.emulator import Emulator, EmulatorConfig  # noqa: E402
from sim_backend.models.common import VehicleInput  # noqa: E402
from sim_backend.models.simplified import load_simplified_params  # noqa: E402
from sim_backend.shipped import shipped_file  # noqa: E402

MISSION = shipped_file("missions", "cea2012")


class FullNavdataRunner(FlightRunner):
    """The runner with the 200 Hz full navdata stream instead of demo mode."""

    def _link_config(self) -> LinkConfig:
        return dataclasses.replace(super()._link_config(), navdata_mode="full")


def longer(mission: Mission, factor: int) -> Mission:
    """The route flown ``factor`` times, alternately forth and back (same points: the fence fits)."""
    forth = list(mission.checkpoints)
    back = forth[::-1]
    points = list(forth)
    for leg in range(1, factor):
        points += (back if leg % 2 else forth)[1:]
    if factor == 1:
        return mission
    longer_mission = dataclasses.replace(mission, checkpoints=tuple(points), name=f"{mission.name}x{factor}")
    object.__setattr__(longer_mission, "source", mission.source)
    return longer_mission


MISSION_TIMEOUT_S = 200.0  # for the 1x route; a longer route gets this times its factor


def fly(
    mission: Mission, model: str, full: bool, timeout_s: float = MISSION_TIMEOUT_S
) -> tuple[float, float, dict[str, object]]:
    """One lockstep flight; returns (simulated s, CPU s, report)."""
    profile, _ = resolve_profile(mission.controller)
    design = load_simplified_params(mission.design_model_path())
    backend = LockstepBackend(SimOptions(model=model, seed=1))  # type: ignore[arg-type]
    cls = FullNavdataRunner if full else FlightRunner
    runner = cls(mission, profile, design, backend, options=RunnerOptions(mission_timeout_s=timeout_s))
    t0 = time.process_time()
    report = runner.run()
    wall = time.process_time() - t0
    return float(report["duration_s"]), wall, report


def bare_physics(model: str, seconds: float) -> float:
    """CPU seconds of the model alone for ``seconds`` of simulated time at 200 Hz."""
    emu = Emulator(EmulatorConfig(model=model, seed=1))  # type: ignore[arg-type]
    m = emu.model
    m.reset(z_m=1.0)
    vin = VehicleInput(-0.1, 0.1, 0.0, 0.0, hover=False, motors_on=True)
    steps = round(seconds / 0.005)
    t0 = time.process_time()
    for _ in range(steps):
        m.step(0.005, vin)
        m.sensors()
    return time.process_time() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="simplified", choices=("simplified", "physical"))
    ap.add_argument("--quick", action="store_true", help="skip the 4x route")
    a = ap.parse_args(argv)
    mission = load_mission(MISSION)

    sim_s, wall_s, report = fly(mission, a.model, full=False)
    bare_wall = bare_physics(a.model, sim_s)
    rtf, bare_rtf = sim_s / wall_s, sim_s / bare_wall
    print(f"model {a.model}; {mission.name} ({mission.path_length_m:.1f} m), completed {report['completed']}")
    print(f"{'case':44s} {'sim s':>7s} {'CPU s':>7s} {'RTF':>8s} {'ratio':>7s}")
    line = "{:44s} {:7.1f} {:7.2f} {:7.0f}x {:7.2f}"
    print(line.format("bare physics loop (200 Hz), baseline", sim_s, bare_wall, bare_rtf, 1.0))
    print(line.format("full flight, demo navdata 15 Hz", sim_s, wall_s, rtf, rtf / bare_rtf))
    print(f"RATIO lockstep_rtf_vs_bare_physics {rtf / bare_rtf:.3f} (RTF {rtf:.0f}x, bare {bare_rtf:.0f}x)")
    # The machine-readable last line (bench/run_all.py's contract): growth figures only with
    # route_xN_completed and x1_completed true.
    result: dict[str, object] = {
        "lockstep_rtf": round(rtf, 2),
        "lockstep_rtf_vs_bare_physics": round(rtf / bare_rtf, 4),
        "x1_completed": report["completed"] is True,
    }

    fsim, fwall, freport = fly(mission, a.model, full=True)
    frtf = fsim / fwall
    packets = f"   ({freport['link']['navdata_received']} vs {report['link']['navdata_received']} packets)"  # type: ignore[index]
    print(line.format("full flight, full navdata 200 Hz", fsim, fwall, frtf, frtf / bare_rtf) + packets)
    print(
        f"RATIO full_navdata_cost_vs_demo {(fwall / fsim) / (wall_s / sim_s):.3f} (CPU per simulated second)"
    )
    result["full_navdata_cost_vs_demo"] = round((fwall / fsim) / (wall_s / sim_s), 4)

    per_m = wall_s / mission.path_length_m
    for factor in (2,) if a.quick else (2, 4):
        m = longer(mission, factor)
        lsim, lwall, lrep = fly(m, a.model, full=False, timeout_s=MISSION_TIMEOUT_S * factor)
        result[f"route_x{factor}_completed"] = lrep["completed"] is True
        print(
            f"{f'route x{factor} ({m.path_length_m:.0f} m), demo navdata':44s} {lsim:7.1f} {lwall:7.2f} "
            f"{lsim / lwall:7.0f}x {(lsim / lwall) / bare_rtf:7.2f}   completed {lrep['completed']}"
        )
        if lrep["completed"] is not True or report["completed"] is not True:
            print(
                f"route x{factor}: growth not reported (x{factor} completed {lrep['completed']},"
                f" x1 completed {report['completed']}; failsafe {lrep.get('failsafe')})"
            )
            continue
        growth = (lwall / m.path_length_m) / per_m
        print(f"RATIO route_x{factor}_cpu_per_metre_vs_x1 {growth:.3f} (1.0 = linear in the route length)")
        result[f"route_x{factor}_cpu_per_metre_vs_x1"] = round(growth, 4)
    print("RESULT " + json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
