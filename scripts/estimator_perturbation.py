"""Inject an error into the filter's state mid-flight and see whether the loop recovers.

A lockstep flight of a shipped mission; 3 s into the mission one state of the Kalman filter is
offset (``pos``: x position in m, ``wind``: x wind in m/s, ``speed``: the x body-speed state s1);
prints whether the mission completed, its true-path d_max and the failsafes (docs/estimator.md,
"Recovery from a diverged state").

    python scripts/estimator_perturbation.py wind 2.0
"""

from __future__ import annotations

import argparse
import json

from groundstation.backends import LockstepBackend, SimOptions
from groundstation.control.controller import ControllerProfile
from groundstation.estimation import PX, S1X, WX
from groundstation.mission import load_mission
from groundstation.runner import FlightRunner, Phase
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

STATES = {"pos": PX, "wind": WX, "speed": S1X}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("state", choices=sorted(STATES))
    parser.add_argument("offset", type=float)
    parser.add_argument("--mission", default="square_short")
    parser.add_argument("--after-s", type=float, default=3.0, help="seconds into the mission")
    args = parser.parse_args()
    mission = load_mission(shipped_file("missions", args.mission))
    done: dict[str, float] = {}

    def tick(runner: FlightRunner, now: float) -> None:
        start = runner.mission_start_s
        if runner.phase is Phase.MISSION and start is not None and now >= start + args.after_s and not done:
            done["t"] = now
            assert runner.estimator is not None
            runner.estimator.kf.xl[STATES[args.state]] += args.offset

    runner = FlightRunner(
        mission,
        ControllerProfile(name="perturbation"),
        load_simplified_params(mission.design_model_path()),
        LockstepBackend(SimOptions()),
        on_tick=tick,
    )
    report = runner.run()
    print(
        json.dumps(
            {
                "state": args.state,
                "offset": args.offset,
                "completed": report["completed"],
                "d_max_m": report["d_max_m"],
                "duration_s": report["duration_s"],
                "failsafes": report["failsafe_actions"],
            }
        )
    )


if __name__ == "__main__":
    main()
