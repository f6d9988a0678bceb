"""``groundstation fly MISSION``: take off, fly the route, land, write the report and the flight log.

Stopping (``groundstation/operator.py``, ``docs/safety.md``): when stdin is a terminal any key lands at
once and a second key cuts the motors; Ctrl-C does the same; SIGTERM / SIGHUP land.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path
from typing import Any

from ardrone_proto.constants import DRONE_DEFAULT_IP
from groundstation.backends import BACKENDS, SimOptions, create_backend
from groundstation.control.controller import ControllerProfile
from groundstation.errors import UserError
from groundstation.experiment import StepExperimentController, experiment_mission
from groundstation.experiment import design_model_path as experiment_design_model
from groundstation.flight_outputs import (
    add_foxglove_arguments,
    close_sinks,
    flight_sink,
    open_flight_log,
    start_live,
)
from groundstation.identify import load_step_experiment
from groundstation.mission import Mission, load_mission, resolve_controller_path, resolve_mission_path
from groundstation.operator import KeyStop, operator_signals
from groundstation.runner import FlightRunner, MissionController, OperatorInput, RunnerOptions, write_report
from sim_backend.configfile import load_config, read_yaml
from sim_backend.faults import FaultConfig
from sim_backend.models.physical import load_physical_params
from sim_backend.models.simplified import SimplifiedParams, load_simplified_params
from sim_backend.shipped import resolve_config


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "fly",
        help="fly a mission (real drone, loopback emulator, or lockstep simulation)",
        description="Take off, fly the mission's checkpoints with the paper's FSM controller, land.",
    )
    parser.add_argument("mission", help="mission: a shipped mission's name (cea2012) or a YAML path")
    parser.add_argument(
        "--backend", default="sim", help=f"one of: {', '.join(sorted(BACKENDS))} (default sim)"
    )
    parser.add_argument(
        "--drone-ip", default=DRONE_DEFAULT_IP, help="address of a real drone (backend drone)"
    )
    parser.add_argument("--report", type=Path, help="write the JSON report here")
    parser.add_argument("--log", type=Path, help="write the MCAP flight log here")
    parser.add_argument("--controller", help="controller profile name or path (default: the mission's)")
    parser.add_argument(
        "--model",
        choices=("simplified", "physical"),
        default="simplified",
        help="vehicle model of the emulated drone (sim, lockstep)",
    )
    parser.add_argument(
        "--model-file", help="the emulated drone's model: a shipped model's name (cea2013) or a YAML path"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the emulated drone's noise")
    parser.add_argument("--mocap-noise-m", type=float, default=0.0, help="fake Motive position noise (m)")
    parser.add_argument("--delay-ms", type=float, default=0.0, help="emulated Wi-Fi delay on AT and navdata")
    parser.add_argument("--loss", type=float, default=0.0, help="emulated packet loss rate, both ways")
    parser.add_argument(
        "--wind",
        type=float,
        nargs=2,
        metavar=("WX", "WY"),
        default=(0.0, 0.0),
        help="constant wind on the emulated drone (m/s, world frame)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument(
        "--navdata",
        choices=("demo", "full"),
        default="demo",
        help="navdata mode: demo (15 Hz, the SDK default) or full (200 Hz)",
    )
    parser.add_argument(
        "--no-log", action="store_true", help="do not write a flight log (default: out/flights/...)"
    )
    parser.add_argument(
        "--no-keys",
        action="store_true",
        help="do not watch the terminal for stop keys (Ctrl-C still lands, then cuts the motors)",
    )
    add_foxglove_arguments(parser)
    parser.set_defaults(func=run)


def default_log_path(mission: Mission) -> Path:
    """Every flight is logged: ``out/flights/<mission>-<UTC time>.mcap`` unless told otherwise."""
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%d-%H%M%S")
    return Path("out") / "flights" / f"{mission.name}-{stamp}.mcap"


def load_profile(path_or_name: str | Path) -> ControllerProfile:
    path = resolve_controller_path(path_or_name)
    return load_config(path, ControllerProfile)


def load_design_model(mission: Mission) -> SimplifiedParams:
    return load_simplified_params(mission.design_model_path())


def sim_options_from_args(args: argparse.Namespace, mission: Mission | None = None) -> SimOptions:
    for name in ("loss", "delay_ms", "mocap_noise_m"):
        value = getattr(args, name)
        if not value >= 0:
            raise UserError(f"--{name.replace('_', '-')}: got {value}, expected a number >= 0")
    if args.loss >= 1:
        raise UserError(f"--loss: got {args.loss}, expected a rate below 1")
    faults = FaultConfig(loss=args.loss, delay_s=args.delay_ms / 1000.0)
    model_file = args.model_file
    if model_file is not None:
        model_file = resolve_config("models" if args.model == "simplified" else "drones", model_file)
        # Checked now, before a flight log is opened: a bad file is the user's mistake (exit 2).
        if args.model == "simplified":
            load_simplified_params(model_file)
        else:
            load_physical_params(model_file)
    if model_file is None and args.model == "simplified" and mission is not None:
        # Nominal case: the emulated drone is the mission's design model (the identified drone).
        model_file = mission.design_model_path()
    return SimOptions(
        model=args.model,
        model_file=model_file,
        seed=args.seed,
        mocap_noise_std_m=args.mocap_noise_m,
        at_faults=faults,
        navdata_faults=faults,
        wind_mps=(float(args.wind[0]), float(args.wind[1])),
    )


def _is_step_experiment(path: Path) -> bool:
    data = read_yaml(path)
    return isinstance(data, dict) and data.get("kind") == "step_experiment"


def run(args: argparse.Namespace) -> int:
    controller: MissionController | None = None
    targets: tuple[tuple[float, float], ...] | None = None
    args.mission = resolve_mission_path(args.mission)
    if _is_step_experiment(args.mission):
        # A step experiment: the open-loop schedule flies the MISSION phase; its room is the fence.
        experiment = load_step_experiment(args.mission)
        mission = experiment_mission(experiment)
        object.__setattr__(mission, "source", Path(args.mission).resolve())
        controller, targets = StepExperimentController(experiment), ()
        profile_path = resolve_controller_path(args.controller or "high_precision")
        profile = load_profile(profile_path)
        design_path = experiment_design_model(experiment, Path(args.mission).resolve().parent)
        design_model = load_simplified_params(design_path)
    else:
        mission = load_mission(args.mission)
        profile_path = resolve_controller_path(args.controller or mission.controller_path())
        profile = load_profile(profile_path)
        design_path = mission.design_model_path()
        design_model = load_design_model(mission)
    sim_options = sim_options_from_args(args, mission)
    backend = create_backend(args.backend, drone_ip=args.drone_ip, mocap=mission.mocap, sim=sim_options)
    operator = OperatorInput()
    mission_text = Path(args.mission).read_text(encoding="utf-8")
    progress = None if args.quiet else sys.stderr
    log_path = args.log if args.log else (None if args.no_log else default_log_path(mission))
    live = start_live(args, mission, None)  # first: a taken port fails before any file is written
    log = None
    if log_path is not None:
        log = open_flight_log(
            log_path,
            mission_text,
            mission=mission,
            profile_name=profile.name,
            profile_path=profile_path,
            design_model_path=design_path,
            backend=backend.name,
            seed=args.seed,
            plant=args.model,
            plant_file=sim_options.model_file,
            extra={"navdata_mode": args.navdata},
        )
    sink, hub = flight_sink(log, live, real_time=not backend.clock.simulated)
    try:
        keys = KeyStop(operator, out=sys.stderr)

        def poll_keys(runner: FlightRunner, now: float) -> None:
            keys.poll(now)

        runner = FlightRunner(
            mission,
            profile,
            design_model,
            backend,
            log=sink,
            options=RunnerOptions(navdata_mode=args.navdata),
            progress=progress,
            operator=operator,
            on_tick=None if args.no_keys else poll_keys,
            controller=controller,
            targets=targets,
        )
        with operator_signals(operator, sys.stderr):
            if args.no_keys:
                report = runner.run()
            else:
                with keys:
                    if keys.active and progress is not None:
                        print("press any key to land, a second key to cut the motors", file=progress)
                    report = runner.run()
    finally:
        close_sinks(hub)
    if args.report:
        write_report(report, args.report)
    summary = {
        k: report[k]
        for k in (
            "completed",
            "waypoints_reached",
            "waypoints_total",
            "route_time_s",
            "v_mean_mps",
            "d_mean_m",
            "d_max_m",
            "gpp",
            "failsafe",
        )
    }
    print(json.dumps(summary, default=str))
    if log_path is not None and progress is not None:
        print(f"flight log: {log_path}", file=progress)
    return 0 if report["completed"] and report["failsafe"] is None else 1
