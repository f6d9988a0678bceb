"""``groundstation fly MISSION``: take off, fly the route, land, write the report and the flight log.

Stopping (``groundstation/operator.py``, ``docs/safety.md``): when stdin is a terminal any key lands at
once and a second key cuts the motors; Ctrl-C does the same; SIGTERM / SIGHUP land.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ardrone_proto.constants import AT_PORT, DRONE_DEFAULT_IP, NAVDATA_PORT
from groundstation.commands._args import (
    add_console_options,
    add_log_compression_option,
    finite_float,
    ipv4,
    output_file,
    port,
    port_offset,
    seed,
)
from groundstation.errors import UserError
from groundstation.flight_outputs import add_foxglove_arguments

if TYPE_CHECKING:  # the heavy modules are imported by run(): `fly --help` stays fast
    from groundstation.backends import SimOptions
    from groundstation.control.controller import ControllerProfile
    from groundstation.mission import Mission
    from groundstation.mocap import MocapConfig
    from sim_backend.models.simplified import SimplifiedParams

# The backend registry's names (groundstation.backends.BACKENDS; a unit test keeps them in step).
BACKEND_NAMES = ("drone", "lockstep", "model", "sim")
DRONE_PORT_OPTIONS = ("port_offset", "navdata_port", "at_port", "mocap_command_port", "mocap_data_port")
log = logging.getLogger("groundstation.fly")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "fly",
        help="fly a mission (real drone, loopback emulator, or lockstep simulation)",
        description="Take off, fly the mission's checkpoints with the paper's FSM controller, land.",
    )
    parser.add_argument("mission", help="mission: a shipped mission's name (cea2012) or a YAML path")
    parser.add_argument("--backend", choices=BACKEND_NAMES, default="sim", help="default sim")
    parser.add_argument(
        "--drone-ip", type=ipv4, default=DRONE_DEFAULT_IP, help="IPv4 address of the drone (backend drone)"
    )
    ports = parser.add_argument_group(
        "drone ports (backend drone)",
        "a drone or `groundstation emulate` on other ports than the standard ones: the same options",
    )
    ports.add_argument(
        "--port-offset",
        type=port_offset,
        default=0,
        help="add N to every standard port (navdata 5554, AT 5556, NatNet command/data of the mission)",
    )
    ports.add_argument(
        "--navdata-port", type=port, help=f"navdata UDP port (default {NAVDATA_PORT} + offset)"
    )
    ports.add_argument("--at-port", type=port, help=f"AT command UDP port (default {AT_PORT} + offset)")
    ports.add_argument(
        "--mocap-command-port", type=port, help="NatNet command port (default: the mission's + offset)"
    )
    ports.add_argument(
        "--mocap-data-port", type=port, help="NatNet data port (default: the mission's + offset)"
    )
    parser.add_argument("--report", type=output_file, help="write the JSON report here")
    parser.add_argument("--log", type=output_file, help="write the MCAP flight log here")
    add_log_compression_option(parser)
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
    parser.add_argument("--seed", type=seed, default=0, help="seed of the emulated drone's noise (>= 0)")
    parser.add_argument(
        "--mocap-noise-m",
        type=finite_float(0.0, 1.0),
        default=0.0,
        help="fake Motive position noise, standard deviation (m, 0..1)",
    )
    parser.add_argument(
        "--delay-ms",
        type=finite_float(0.0, 10_000.0),
        default=0.0,
        help="emulated Wi-Fi delay on AT and navdata (ms, 0..10000)",
    )
    parser.add_argument(
        "--loss",
        type=finite_float(0.0, 1.0, high_open=True),
        default=0.0,
        help="emulated packet loss rate, both ways (0 <= rate < 1)",
    )
    parser.add_argument(
        "--wind",
        type=finite_float(-20.0, 20.0),
        nargs=2,
        metavar=("WX", "WY"),
        default=(0.0, 0.0),
        help="constant wind on the emulated drone (m/s, world frame, each within ±20)",
    )
    # A real room (issue 11): gusts, motion-capture latency and rate, navdata noise, assumed delay.
    parser.add_argument(
        "--gust", type=finite_float(0.0, 20.0), default=0.0, help="gust amplitude on top of --wind (m/s)"
    )
    parser.add_argument(
        "--mocap-latency-ms", type=finite_float(0.0, 1000.0), default=0.0, help="fake Motive latency (ms)"
    )
    parser.add_argument(
        "--mocap-rate-hz",
        type=finite_float(1.0, 200.0),
        default=100.0,
        help="fake Motive frame rate (Hz, 200 / n)",
    )
    parser.add_argument(
        "--navdata-noise", type=finite_float(0.0, 5.0), default=0.0, help="navdata speed noise std (m/s)"
    )
    parser.add_argument(
        "--jitter-ms",
        type=finite_float(0.0, 10_000.0),
        default=0.0,
        help="emulated extra delay, uniform [0, J] ms",
    )
    parser.add_argument(
        "--link-delay-ms",
        type=finite_float(0.0, 10_000.0),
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
        "--realtime",
        action="store_true",
        help="real-time backends (meant for drone): the flight loop's thread under SCHED_FIFO, to "
        "receive 200 Hz navdata on time on a loaded machine (docs/performance.md); needs root or "
        "CAP_SYS_NICE, else one warning",
    )
    parser.add_argument(
        "--no-keys",
        action="store_true",
        help="do not watch the terminal for stop keys (Ctrl-C still lands, then cuts the motors)",
    )
    add_console_options(parser, switch=True)
    parser.add_argument(
        "--video",
        type=output_file,
        metavar="FILE.mp4",
        help="record the drone's video to an MP4 (logged on /video, shown in the console)",
    )
    add_foxglove_arguments(parser)
    parser.set_defaults(func=run)


def default_log_path(mission: Mission) -> Path:
    """Every flight is logged: ``out/flights/<mission>-<UTC time>.mcap`` unless told otherwise."""
    from groundstation.pathnames import safe_file_name

    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%d-%H%M%S")
    return Path("out") / "flights" / f"{safe_file_name(mission.name)}-{stamp}.mcap"


def load_profile(path_or_name: str | Path) -> ControllerProfile:
    from groundstation.control.controller import ControllerProfile
    from groundstation.mission import resolve_controller_path
    from sim_backend.configfile import load_config

    return load_config(resolve_controller_path(path_or_name), ControllerProfile)


def load_design_model(mission: Mission) -> SimplifiedParams:
    from sim_backend.models.simplified import load_simplified_params

    return load_simplified_params(mission.design_model_path())


def sim_options_from_args(args: argparse.Namespace, mission: Mission | None = None) -> SimOptions:
    """The emulated drone of ``sim``/``lockstep``; the numbers were range-checked by the parser."""
    from groundstation.backends import SimOptions
    from sim_backend.faults import FaultConfig
    from sim_backend.models.physical import load_physical_params
    from sim_backend.models.simplified import load_simplified_params
    from sim_backend.shipped import resolve_config

    # The rate must be a whole number of the emulator's 5 ms physics steps (checked here, with the
    # other numbers range-checked by the parser).
    steps = 200.0 / args.mocap_rate_hz
    if abs(steps - round(steps)) > 1e-6:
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


def drone_ports(args: argparse.Namespace, mocap: MocapConfig) -> tuple[int, int, MocapConfig]:
    """Navdata and AT ports and the mocap settings of the ``drone`` backend: the standard ports (the
    mission's for NatNet) plus ``--port-offset``, each overridden by its own option."""
    if args.backend != "drone":
        given = [name for name in DRONE_PORT_OPTIONS if getattr(args, name) not in (None, 0)]
        if given:
            raise UserError(f"--{given[0].replace('_', '-')}: only with --backend drone")
        return NAVDATA_PORT, AT_PORT, mocap
    offset: int = args.port_offset
    navdata = NAVDATA_PORT + offset if args.navdata_port is None else args.navdata_port
    at = AT_PORT + offset if args.at_port is None else args.at_port
    command = mocap.command_port + offset if args.mocap_command_port is None else args.mocap_command_port
    data = mocap.data_port + offset if args.mocap_data_port is None else args.mocap_data_port
    for name, value in (("navdata", navdata), ("at", at), ("mocap-command", command), ("mocap-data", data)):
        if not 0 < value <= 65535:
            raise UserError(f"--port-offset: the {name} port would be {value}, expected 1..65535")
    return navdata, at, dataclasses.replace(mocap, command_port=command, data_port=data)


def assumed_link_delay_s(args: argparse.Namespace) -> tuple[float, float]:
    """(AT, navdata) one-way delays for the estimator: --link-delay-ms, else what the emulated link
    is told to add (none for a real drone)."""
    if args.link_delay_ms is not None:
        d = args.link_delay_ms / 1000.0
    elif args.backend == "drone":
        d = 0.0
    else:
        d = (args.delay_ms + 0.5 * args.jitter_ms) / 1000.0
    return d, d


def _is_step_experiment(path: Path) -> bool:
    from sim_backend.configfile import read_yaml

    data = read_yaml(path)
    return isinstance(data, dict) and data.get("kind") == "step_experiment"


def _round(value: Any, digits: int) -> Any:
    return round(value, digits) if isinstance(value, float) else value


# What each figure means, to the digit: positions in mm, speeds in cm/s, times in ms (the clocks
# tick in ms), GPP to 0.01. The runner's report keeps full precision internally.
_REPORT_DIGITS = {
    "route_time_s": 3,
    "path_length_m": 3,
    "v_mean_mps": 2,
    "d_mean_m": 3,
    "d_max_m": 3,
    "gpp": 2,
    "duration_s": 3,
}


def rounded_report(report: dict[str, Any]) -> dict[str, Any]:
    """The report with its headline figures rounded to what they mean (see ``_REPORT_DIGITS``)."""
    out = dict(report)
    for key, digits in _REPORT_DIGITS.items():
        if key in out:
            out[key] = _round(out[key], digits)
    if isinstance(out.get("truth"), dict):
        out["truth"] = {k: _round(v, 3) for k, v in out["truth"].items()}
    return out


def provenance(
    args: argparse.Namespace,
    *,
    mission: Mission,
    profile: ControllerProfile,
    profile_file: Path | None,
    design_model_file: Path | None,
    sim: SimOptions,
    ports: tuple[int, int, MocapConfig],
) -> dict[str, Any]:
    """What produced a report: enough to fly it again and to know which code flew it."""
    import platform

    from groundstation import __version__

    options: dict[str, Any] = {
        "navdata": args.navdata,
        "delay_ms": args.delay_ms,
        "loss": args.loss,
        "wind_mps": [float(w) for w in args.wind],
        "mocap_noise_m": args.mocap_noise_m,
    }
    if args.backend == "drone":
        plant: dict[str, Any] = {"model": "real drone", "drone_ip": args.drone_ip}
        options |= {"navdata_port": ports[0], "at_port": ports[1]}
        options |= {"mocap_command_port": ports[2].command_port, "mocap_data_port": ports[2].data_port}
    else:
        plant = {"model": sim.model, "file": str(sim.model_file) if sim.model_file else None}
    return {
        "version": __version__,
        "python": platform.python_version(),
        "mission": {"name": mission.name, "file": str(Path(args.mission).resolve())},
        "controller": {"name": profile.name, "file": str(profile_file) if profile_file else None},
        "design_model": {"file": str(design_model_file) if design_model_file else None},
        "plant": plant,
        "seed": args.seed,
        "backend": args.backend,
        "options": options,
    }


def run(args: argparse.Namespace) -> int:
    from groundstation.backends import create_backend
    from groundstation.console import open_console
    from groundstation.experiment import StepExperimentController, experiment_mission
    from groundstation.experiment import design_model_path as experiment_design_model
    from groundstation.flight_outputs import close_sinks, flight_sink, open_flight_log, start_live
    from groundstation.identify import load_step_experiment
    from groundstation.mission import load_mission, resolve_controller_path, resolve_mission_path
    from groundstation.operator import OperatorControl, key_poller, run_with_stop_keys
    from groundstation.runner import (
        FlightRunner,
        MissionController,
        OperatorInput,
        RunnerOptions,
        write_report,
    )
    from groundstation.video import FlightVideo, check_video_path
    from sim_backend.configfile import read_yaml_text
    from sim_backend.models.simplified import load_simplified_params
    from sim_backend.pacing import enable_realtime, restore_realtime

    controller: MissionController | None = None
    targets: tuple[tuple[float, float], ...] | None = None
    args.mission = resolve_mission_path(args.mission)
    if _is_step_experiment(args.mission):
        # A step experiment: the open-loop schedule flies the MISSION phase; its room is the fence.
        experiment = load_step_experiment(args.mission)
        mission = experiment_mission(experiment)
        object.__setattr__(mission, "source", Path(args.mission).resolve())
        controller, targets = StepExperimentController(experiment), ()
        profile_ref: str | Path = args.controller or "high_precision"
        design_file = experiment_design_model(experiment, Path(args.mission).resolve().parent)
    else:
        mission = load_mission(args.mission)
        profile_ref = args.controller or mission.controller_path()
        design_file = mission.design_model_path()
    profile_file = resolve_controller_path(profile_ref)
    profile = load_profile(profile_file)
    design_model = load_simplified_params(design_file)
    sim = sim_options_from_args(args, mission)
    if args.video is not None:
        check_video_path(args.video)
        sim = dataclasses.replace(sim, video=True)  # the emulator serves its camera
    ports = drone_ports(args, mission.mocap)
    backend = create_backend(
        args.backend,
        drone_ip=args.drone_ip,
        mocap=ports[2],
        sim=sim,
        navdata_port=ports[0],
        at_port=ports[1],
    )
    origin = provenance(
        args,
        mission=mission,
        profile=profile,
        profile_file=profile_file,
        design_model_file=design_file,
        sim=sim,
        ports=ports,
    )
    operator = OperatorInput()
    mission_text = str(read_yaml_text(args.mission))
    progress = None if args.quiet or getattr(args, "global_quiet", 0) else sys.stderr
    log_path = args.log if args.log else (None if args.no_log else default_log_path(mission))
    live = start_live(args, mission, None)  # first: a taken port fails before any file is written
    flight_log = None
    if log_path is not None:
        flight_log = open_flight_log(
            log_path,
            mission_text,
            compression=args.log_compression,
            mission=mission,
            profile_name=profile.name,
            profile_path=profile_file,
            design_model_path=design_file,
            backend=backend.name,
            seed=args.seed,
            plant=args.model,
            plant_file=sim.model_file,
            extra={"navdata_mode": args.navdata},
        )
    sink, hub = flight_sink(flight_log, live, real_time=not backend.clock.simulated)
    control = OperatorControl() if args.console else None
    console = None
    video = None
    realtime = None  # SCHED_FIFO for the flight loop (--realtime)
    try:
        if args.video is not None:
            video = FlightVideo(args.video, backend, sink, out=progress)  # own thread; closed below
            sink = video.log_sink
        if control is not None:
            console = open_console(
                control, mission, port=args.console_port, bind=args.console_bind, out=sys.stderr
            )
            if video is not None:
                video.feed_console(console.server.video)
        keys, poll_keys = key_poller(operator)
        runner = FlightRunner(
            mission,
            profile,
            design_model,
            backend,
            log=console.attach(sink) if console is not None else sink,
            options=RunnerOptions(navdata_mode=args.navdata, link_delay_s=assumed_link_delay_s(args)),
            progress=progress,
            operator=operator,
            on_tick=None if args.no_keys else poll_keys,
            controller=controller,
            targets=targets,
            control=control,
        )
        if args.realtime and not backend.clock.simulated:  # a simulated clock never sleeps
            realtime = enable_realtime(lock_memory=False)  # this thread only (sim_backend.pacing)
        report = run_with_stop_keys(runner, operator, None if args.no_keys else keys, progress)
    finally:
        restore_realtime(realtime)
        if video is not None:
            video.close()
        if console is not None:
            console.close()
        close_sinks(hub)
    report = rounded_report(report) | {"provenance": origin}
    if args.report:
        try:
            write_report(report, args.report)
        except OSError as exc:  # checked by the parser; a disk that filled up during the flight
            raise UserError(f"--report: cannot write {args.report} ({exc.strerror or exc})") from None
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
        log.info("flight log: %s", log_path)
    if args.report and progress is not None:
        log.info("report: %s", args.report)
    return 0 if report["completed"] and report["failsafe"] is None else 1
