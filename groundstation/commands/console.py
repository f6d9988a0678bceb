"""``groundstation console --drone-ip IP``: manual flight from the browser console, no mission route.

The drone waits on the ground until the operator presses Take off; then it hovers until flown with
the keys (or the buttons), and the flight ends when it lands. The room (geofence), the drone limits,
the mocap settings and the failsafe thresholds come from ``--mission`` (default cea2012); its route
is not flown. ``--backend sim`` tries it on the loopback emulator.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import TYPE_CHECKING, Any

from ardrone_proto.constants import DRONE_DEFAULT_IP
from groundstation.commands._args import (
    add_console_options,
    add_log_compression_option,
    finite_float,
    ipv4,
    output_file,
    port_offset,
    seed,
)
from groundstation.commands.fly import (
    BACKEND_NAMES,
    default_log_path,
    load_design_model,
    load_profile,
    sim_options_from_args,
)
from groundstation.errors import UserError

if TYPE_CHECKING:  # the heavy modules are imported by run(): `console --help` stays fast
    from groundstation.backends import Backend
    from groundstation.mission import Mission

MANUAL_FLIGHT_LIMIT_S = 3600.0  # the battery ends a manual flight long before this


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "console",
        help="fly by hand from the browser console (no mission route)",
        description="Serve the operator console and fly manually: take off, teleop, land.",
    )
    parser.add_argument("--drone-ip", type=ipv4, default=DRONE_DEFAULT_IP, help="address of the drone")
    parser.add_argument(
        "--port-offset",
        type=port_offset,
        default=0,
        help="add N to the drone's AT and navdata ports (emulate --port-offset)",
    )
    parser.add_argument(
        "--backend", choices=BACKEND_NAMES, default="drone", help="drone (default), sim or lockstep"
    )
    parser.add_argument(
        "--mission", default="cea2012", help="room, limits and failsafes from this mission (route not flown)"
    )
    parser.add_argument("--report", type=output_file, help="write the JSON report here")
    parser.add_argument("--log", type=output_file, help="write the MCAP flight log here")
    parser.add_argument("--no-log", action="store_true", help="do not write a flight log")
    add_log_compression_option(parser)
    parser.add_argument("--no-keys", action="store_true", help="do not watch the terminal for stop keys")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    # The emulated drone of --backend sim/lockstep (same meaning as for fly).
    parser.add_argument(
        "--model", choices=("simplified", "physical"), default="simplified", help=argparse.SUPPRESS
    )
    parser.add_argument("--model-file", help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=seed, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--mocap-noise-m", type=finite_float(0.0, 1.0), default=0.0, help=argparse.SUPPRESS)
    parser.add_argument("--delay-ms", type=finite_float(0.0, 10_000.0), default=0.0, help=argparse.SUPPRESS)
    parser.add_argument(
        "--loss", type=finite_float(0.0, 1.0, high_open=True), default=0.0, help=argparse.SUPPRESS
    )
    parser.add_argument(
        "--wind", type=finite_float(-20.0, 20.0), nargs=2, default=(0.0, 0.0), help=argparse.SUPPRESS
    )
    # fly's room conditions (issue 11), at their defaults: the console's emulated drone is nominal.
    parser.set_defaults(
        gust=0.0, mocap_latency_ms=0.0, mocap_rate_hz=100.0, navdata_noise=0.0, jitter_ms=0.0, video=None
    )
    add_console_options(parser, switch=False)
    parser.set_defaults(func=run)


def console_backend(args: argparse.Namespace, mission: Mission) -> Backend:
    """The backend named by ``--backend``. ``--port-offset`` moves the drone's AT and navdata ports
    and the mission's NatNet ports, as ``groundstation emulate --port-offset`` does on its side."""
    from groundstation.backends import DroneBackend, create_backend

    offset = args.port_offset
    mocap = mission.mocap
    if offset and args.backend == "drone":
        mocap = dataclasses.replace(
            mocap, command_port=mocap.command_port + offset, data_port=mocap.data_port + offset
        )
    backend = create_backend(
        args.backend, drone_ip=args.drone_ip, mocap=mocap, sim=sim_options_from_args(args, mission)
    )
    if isinstance(backend, DroneBackend):
        backend.navdata_port += args.port_offset
        backend.at_port += args.port_offset
    elif args.port_offset:
        raise UserError(
            f"--port-offset: only for --backend drone (the {args.backend} backend picks free ports)"
        )
    return backend


def run(args: argparse.Namespace) -> int:
    from groundstation.console import open_console
    from groundstation.flightlog import FlightLogWriter
    from groundstation.mission import load_mission, resolve_mission_path
    from groundstation.observers import QueuedSink
    from groundstation.operator import ManualController, OperatorControl, key_poller, run_with_stop_keys
    from groundstation.runner import FlightRunner, OperatorInput, RunnerOptions, write_report

    mission_path = resolve_mission_path(args.mission)
    mission = load_mission(mission_path)
    profile = load_profile(mission.controller_path())
    design_model = load_design_model(mission)
    backend = console_backend(args, mission)
    operator = OperatorInput()
    control = OperatorControl(wait_for_takeoff=True)
    progress = None if args.quiet else sys.stderr
    log_path = args.log if args.log else (None if args.no_log else default_log_path(mission))
    log = None
    if log_path is not None:
        try:
            log_path.parent.mkdir(parents=True, exist_ok=True)
            log = FlightLogWriter(
                log_path, mission_path.read_text(encoding="utf-8"), compression=args.log_compression
            )
        except OSError as exc:
            raise UserError(f"--log: cannot write {log_path} ({exc.strerror or exc})") from None
    # A real-time flight: the log is encoded and written on its own thread, off the tick.
    queued = None if log is None else QueuedSink(log, maxlen=1 << 17, name="flight-log")
    console = None
    try:
        console = open_console(
            control,
            mission,
            port=args.console_port,
            bind=args.console_bind,
            out=sys.stderr,
            manual_flight=True,
        )
        keys, poll_keys = key_poller(operator)
        runner = FlightRunner(
            mission,
            profile,
            design_model,
            backend,
            log=console.attach(queued),
            options=RunnerOptions(mission_timeout_s=MANUAL_FLIGHT_LIMIT_S),
            progress=progress,
            operator=operator,
            on_tick=None if args.no_keys else poll_keys,
            controller=ManualController(),
            targets=(),
            control=control,
        )
        report = run_with_stop_keys(runner, operator, None if args.no_keys else keys, progress, hint=False)
    finally:
        if console is not None:
            console.close()
        if queued is not None:
            queued.close()  # drains the queue, then closes the log
            if queued.dropped:
                print(f"warning: {queued.dropped} flight-log records dropped (too slow)", file=sys.stderr)
    if args.report:
        write_report(report, args.report)
    print(json.dumps({k: report[k] for k in ("duration_s", "failsafe", "control_ticks")}, default=str))
    if log_path is not None and progress is not None:
        print(f"flight log: {log_path}", file=progress)
    return 0 if report["failsafe"] is None or report["failsafe"].get("reasons") == ["operator: land"] else 1
