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
from groundstation.flightlog import FlightLogWriter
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
    # A real room (issue 11): gusts, motion-capture latency and rate, navdata noise, assumed delay.
    parser.add_argument("--gust", type=float, default=0.0, help="gust amplitude on top of --wind (m/s)")
    parser.add_argument("--mocap-latency-ms", type=float, default=0.0, help="fake Motive latency (ms)")
    parser.add_argument("--mocap-rate-hz", type=float, default=100.0, help="fake Motive frame rate (Hz)")
    parser.add_argument("--navdata-noise", type=float, default=0.0, help="navdata speed noise std (m/s)")
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="emulated extra delay, uniform [0, J]")
    parser.add_argument(
        "--link-delay-ms",
        type=float,
        help="one-way delay the estimate is propagated over (default: --delay-ms + --jitter-ms / 2)",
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
    nonneg = ("loss", "delay_ms", "mocap_noise_m", "gust", "mocap_latency_ms", "navdata_noise", "jitter_ms")
    for name in nonneg:
        value = getattr(args, name)
        if not value >= 0:
            raise UserError(f"--{name.replace('_', '-')}: got {value}, expected a number >= 0")
    if args.loss >= 1:
        raise UserError(f"--loss: got {args.loss}, expected a rate below 1")
    steps = 200.0 / args.mocap_rate_hz if args.mocap_rate_hz > 0 else 0.0  # 5 ms physics steps
    if not (1.0 <= args.mocap_rate_hz <= 200.0 and abs(steps - round(steps)) < 1e-6):
        raise UserError(
            f"--mocap-rate-hz: got {args.mocap_rate_hz}, expected 200 / n Hz (a whole number of 5 ms steps)"
        )
    faults = FaultConfig(loss=args.loss, delay_s=args.delay_ms / 1000.0, jitter_s=args.jitter_ms / 1000.0)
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
        gust_mps=args.gust,
        mocap_latency_s=args.mocap_latency_ms / 1000.0,
        mocap_rate_hz=args.mocap_rate_hz,
        navdata_noise_std_mps=args.navdata_noise,
    )


def assumed_link_delay_s(args: argparse.Namespace) -> tuple[float, float]:
    """(AT, navdata) one-way delays for the estimator: --link-delay-ms, else what the emulated link
    is told to add (none for a real drone)."""
    if args.link_delay_ms is not None:
        if not args.link_delay_ms >= 0:
            raise UserError(f"--link-delay-ms: got {args.link_delay_ms}, expected a number >= 0")
        d = args.link_delay_ms / 1000.0
    elif args.backend == "drone":
        d = 0.0
    else:
        d = (args.delay_ms + 0.5 * args.jitter_ms) / 1000.0
    return d, d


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
        profile = load_profile(args.controller or "high_precision")
        design_model = load_simplified_params(
            experiment_design_model(experiment, Path(args.mission).resolve().parent)
        )
    else:
        mission = load_mission(args.mission)
        profile = load_profile(args.controller or mission.controller_path())
        design_model = load_design_model(mission)
    backend = create_backend(
        args.backend, drone_ip=args.drone_ip, mocap=mission.mocap, sim=sim_options_from_args(args, mission)
    )
    operator = OperatorInput()
    mission_text = Path(args.mission).read_text(encoding="utf-8")
    progress = None if args.quiet else sys.stderr
    log_path = args.log if args.log else (None if args.no_log else default_log_path(mission))
    log = None
    if log_path is not None:
        try:
            log_path.parent.mkdir(parents=True, exist_ok=True)
            log = FlightLogWriter(log_path, mission_text)
        except OSError as exc:
            raise UserError(f"--log: cannot write {log_path} ({exc.strerror or exc})") from None
    try:
        keys = KeyStop(operator, out=sys.stderr)

        def poll_keys(runner: FlightRunner, now: float) -> None:
            keys.poll(now)

        runner = FlightRunner(
            mission,
            profile,
            design_model,
            backend,
            log=log,
            options=RunnerOptions(navdata_mode=args.navdata, link_delay_s=assumed_link_delay_s(args)),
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
        if log is not None:
            log.close()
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
