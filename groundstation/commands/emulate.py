"""``groundstation emulate``: serve an emulated AR.Drone 2.0 on loopback until Ctrl-C or --duration."""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from typing import TYPE_CHECKING, Any

from ardrone_proto.natnet import DEFAULT_MULTICAST_GROUP
from groundstation.commands._args import finite_float, int_range, ipv4, port, port_offset, seed
from groundstation.errors import UserError

if TYPE_CHECKING:  # imported by run(): `emulate --help` stays fast
    from sim_backend.emulator import Emulator, EmulatorConfig
    from sim_backend.pacing import RealtimeStatus


def _blackout(text: str) -> tuple[float, float]:
    """``START:END`` seconds of link time, 0 <= START < END, both finite."""
    start_text, sep, end_text = text.partition(":")
    try:
        start, end = float(start_text), float(end_text)
    except ValueError:
        start = end = math.nan
    if not (sep and math.isfinite(start) and math.isfinite(end) and 0 <= start < end):
        raise argparse.ArgumentTypeError(f"got {text!r}, expected START:END seconds with 0 <= START < END")
    return start, end


_rate = finite_float(0.0, 1.0)
log = logging.getLogger("groundstation.emulate")


def _delivery(emulator: Emulator) -> str:
    motive = emulator.motive
    if motive is None:
        return "no mocap"
    cfg = motive.config
    group = f"multicast {cfg.multicast_group}:{cfg.data_port} on loopback"
    return {"multicast": group, "unicast": "unicast", "both": f"{group} and unicast"}[cfg.delivery]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "emulate",
        help="serve an emulated AR.Drone 2.0 (navdata 5554, AT 5556, config 5559, video 5555, FTP 5551)",
        description="Serve an emulated AR.Drone 2.0 that real clients accept, until Ctrl-C or --duration.",
    )
    p.add_argument("--bind", type=ipv4, default="127.0.0.1", help="IPv4 address to bind (default loopback)")
    p.add_argument(
        "--model",
        choices=("physical", "simplified"),
        default="physical",
        help="vehicle model: physical (rigid body, motors, drag) or simplified (the paper's identified "
        "model); default physical",
    )
    p.add_argument(
        "--model-file",
        help="model parameters: a shipped model or drone name (cea2013, ardrone2_indoor) or a YAML path",
    )
    p.add_argument(
        "--mocap",
        choices=("natnet", "qtm", "none"),
        default="none",
        help="also serve a fake OptiTrack Motive (natnet) or Qualisys QTM (qtm) with the pose; default none",
    )
    p.add_argument(
        "--natnet-version", choices=("3.0", "4.1"), default="3.0", help="NatNet version Motive reports"
    )
    p.add_argument(
        "--mocap-delivery",
        choices=("multicast", "unicast", "both"),
        default="multicast",
        help="how NatNet frames are sent: multicast to the group (Motive's default; loopback only, TTL 0), "
        "unicast to each client after its MODELDEF request, or both",
    )
    p.add_argument(
        "--mocap-multicast-group",
        type=ipv4,
        default=DEFAULT_MULTICAST_GROUP,
        help=f"NatNet multicast group (default {DEFAULT_MULTICAST_GROUP})",
    )
    p.add_argument(
        "--port-offset",
        type=port_offset,
        default=0,
        help="add N to every standard port (several drones side by side; `fly --port-offset N` talks to it)",
    )
    p.add_argument("--navdata-port", type=port, help="navdata UDP port (default 5554 + offset; 0: any free)")
    p.add_argument("--at-port", type=port, help="AT command UDP port (default 5556 + offset; 0: any free)")
    p.add_argument("--control-port", type=port, help="control TCP port (default 5559 + offset; 0: any free)")
    p.add_argument("--mocap-command-port", type=port, help="NatNet command UDP port (default 1510 + offset)")
    p.add_argument("--mocap-data-port", type=port, help="NatNet data UDP port (default 1511 + offset)")
    p.add_argument("--video-port", type=port, help="live video TCP port (default 5555 + offset)")
    p.add_argument("--ftp-port", type=port, help="FTP (version.txt) TCP port (default 5551 + offset)")
    p.add_argument("--ftp-media-port", type=port, help="also serve FTP here (a drone's is 21); default off")
    p.add_argument("--no-video", action="store_true", help="do not serve the video stream")
    p.add_argument("--no-ftp", action="store_true", help="do not serve FTP")
    p.add_argument(
        "--video-fps",
        type=finite_float(0.0, 120.0, low_open=True),
        default=30.0,
        help="video frames per second (0 < fps <= 120, default 30)",
    )
    p.add_argument("--video-header-size", type=int, choices=(64, 68), default=68, help="PaVE header bytes")
    p.add_argument("--seed", type=seed, default=0, help="seed of the emulated noise and faults (>= 0)")
    p.add_argument(
        "--battery", type=finite_float(0.0, 100.0), help="initial battery percent (0..100; default full)"
    )
    p.add_argument("--loss", type=_rate, default=0.0, help="loss probability on every link (0..1)")
    p.add_argument(
        "--delay-ms", type=finite_float(0.0, 10_000.0), default=0.0, help="added delay on every link (ms)"
    )
    p.add_argument(
        "--jitter-ms",
        type=finite_float(0.0, 10_000.0),
        default=0.0,
        help="uniform random extra delay, 0..J ms, on every link",
    )
    p.add_argument("--duplicate", type=_rate, default=0.0, help="probability a datagram is sent twice (0..1)")
    p.add_argument("--reorder", type=_rate, default=0.0, help="probability a datagram is held back (0..1)")
    p.add_argument("--corrupt", type=_rate, default=0.0, help="probability a datagram gets a bit flipped")
    p.add_argument(
        "--blackout",
        type=_blackout,
        action="append",
        default=[],
        metavar="START:END",
        help="no datagram passes between START and END seconds (repeatable)",
    )
    p.add_argument(
        "--duration",
        type=finite_float(0.0, 7 * 24 * 3600.0, low_open=True),
        help="serve for S seconds, then exit 0 (default: until Ctrl-C)",
    )
    # Several drones (sim_backend.multidrone): one fake Motive with a rigid body per drone.
    p.add_argument(
        "--drones", type=int_range(1, 64), default=1, help="emulate N drones (rigid bodies ardrone1..N)"
    )
    p.add_argument(
        "--drone-hosts",
        help="comma-separated address per drone (e.g. 127.0.0.2,127.0.0.3), standard ports on each; "
        "default: all on --bind, ports shifted by --port-offset + i * --drone-port-stride",
    )
    p.add_argument(
        "--drone-port-stride",
        type=int_range(1, 1000),
        default=10,
        help="port shift between drones (default 10)",
    )
    p.add_argument(
        "--drone-spacing", type=finite_float(0.0, 100.0), default=1.0, help="start positions apart in x (m)"
    )
    p.add_argument("--qtm-port", type=port, help="--mocap qtm: the fake QTM's RT port (22223 + offset)")
    p.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the serving thread under SCHED_FIFO (priority 10), for 200 Hz navdata within ~0.1 ms on a "
        "loaded machine (docs/performance.md). Default: asked for where the OS grants it (root or "
        "CAP_SYS_NICE), else logged and the default policy; --realtime also locks memory and warns "
        "when refused; --no-realtime: the default policy",
    )
    p.add_argument("--foxglove", action="store_true", help="stream the true state to Foxglove (127.0.0.1)")
    p.add_argument("--foxglove-port", type=port, default=8765, metavar="PORT", help="default 8765 (0: free)")
    p.set_defaults(func=run)


def _run_multi(args: argparse.Namespace) -> int:
    """Several drones and one fake Motive (``--drones N`` or ``--drone-hosts``)."""
    from sim_backend.motive import MotiveConfig
    from sim_backend.multidrone import MultiDroneConfig, MultiDroneServer, body_name

    hosts = tuple(h.strip() for h in args.drone_hosts.split(",")) if args.drone_hosts else ()
    count = len(hosts) if hosts and args.drones == 1 else args.drones
    try:
        motive = MotiveConfig(
            natnet_version=args.natnet_version,
            delivery=args.mocap_delivery,
            multicast_group=args.mocap_multicast_group,
            command_port=1510 + args.port_offset
            if args.mocap_command_port is None
            else args.mocap_command_port,
            data_port=1511 + args.port_offset if args.mocap_data_port is None else args.mocap_data_port,
        )
        config = MultiDroneConfig(
            count=count,
            emulator=build_config(argparse.Namespace(**{**vars(args), "mocap": "none"})),  # one shared
            motive=motive,
            bind=args.bind,
            hosts=hosts,
            base_offset=args.port_offset,
            port_stride=args.drone_port_stride,
            spacing_m=args.drone_spacing,
            video=not args.no_video,
            ftp=not args.no_ftp,
            mocap="qtm" if args.mocap == "qtm" else "natnet",
            qtm_port=22223 + args.port_offset if args.qtm_port is None else args.qtm_port,
        )
        multi = MultiDroneServer(config)
        ports = multi.open()
    except ValueError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"cannot bind the emulators' sockets: {exc}") from None
    for i, p in enumerate(ports):
        log.info(
            "%s",
            f"drone {i + 1} ({body_name(i, count)}) on {config.host(i)}: navdata {p.navdata}, AT {p.at}, "
            f"control {p.control}",
        )
    mocap = (
        f"QTM RT port {multi.qtm.port}"
        if multi.qtm is not None
        else f"NatNet command {multi.motive.config.command_port} data {multi.motive.config.data_port} "
        f"({motive.delivery})"
    )
    log.info("%s, %d rigid bodies", mocap, count)
    status = _realtime(args, threads_inherit=True)  # the drones' serving threads inherit the policy
    try:
        multi.serve(None if args.duration is None else time.monotonic() + args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        _unrealtime(status)
        multi.close()
    return 0


def _realtime(args: argparse.Namespace, threads_inherit: bool = False) -> RealtimeStatus | None:
    """SCHED_FIFO for the calling (serving) thread unless --no-realtime (sim_backend.pacing)."""
    from sim_backend.pacing import serving_realtime

    return serving_realtime(args.realtime, threads_inherit=threads_inherit)


def _unrealtime(status: RealtimeStatus | None) -> None:
    """The thread's policy back (an in-process ``main(["emulate", ...])`` leaves its caller as it was)."""
    from sim_backend.pacing import restore_realtime

    restore_realtime(status)


def build_config(args: argparse.Namespace) -> EmulatorConfig:
    from sim_backend.emulator import EmulatorConfig
    from sim_backend.faults import Blackout, FaultConfig
    from sim_backend.shipped import resolve_config

    try:
        faults = FaultConfig(
            loss=args.loss,
            delay_s=args.delay_ms / 1000.0,
            jitter_s=args.jitter_ms / 1000.0,
            duplicate=args.duplicate,
            reorder=args.reorder,
            corrupt=args.corrupt,
            blackouts=tuple(Blackout(start, end) for start, end in args.blackout),
        )
        return EmulatorConfig(
            model=args.model,
            model_file=None
            if args.model_file is None
            else resolve_config("models" if args.model == "simplified" else "drones", args.model_file),
            seed=args.seed,
            initial_battery_percent=args.battery,
            at_faults=faults,
            navdata_faults=faults,
            mocap_faults=faults,
            mocap=args.mocap,
            natnet_version=args.natnet_version,
            mocap_delivery=args.mocap_delivery,
            mocap_multicast_group=args.mocap_multicast_group,
        )
    except ValueError as exc:
        raise UserError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    if args.drones != 1 or args.drone_hosts or args.mocap == "qtm":
        if args.mocap == "none":
            raise UserError("--drones: several drones are served with --mocap natnet or qtm (one body each)")
        return _run_multi(args)
    from sim_backend.emulator import Emulator
    from sim_backend.server import EmulatorServer, PortInUseError
    from sim_backend.video import VideoConfig

    try:
        video_config = VideoConfig(fps=args.video_fps, header_size=args.video_header_size)
    except ValueError as exc:
        raise UserError(f"--video-{exc}") from None
    emulator = Emulator(build_config(args))  # a bad --model-file is a ConfigFileError: exit 2
    server = EmulatorServer(
        emulator,
        bind=args.bind,
        port_offset=args.port_offset,
        navdata_port=args.navdata_port,
        at_port=args.at_port,
        control_port=args.control_port,
        mocap_command_port=args.mocap_command_port,
        mocap_data_port=args.mocap_data_port,
        video_port=args.video_port,
        ftp_port=args.ftp_port,
        ftp_media_port=args.ftp_media_port,
        video=not args.no_video,
        ftp=not args.no_ftp,
        video_config=video_config,
    )
    try:
        ports = server.open()
    except PortInUseError as exc:  # another emulator or a real client holds it: never share it
        raise UserError(f"{exc}; choose another --port-offset or --{exc.option}") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"cannot bind the emulator's sockets on {args.bind}: {exc}") from None
    log.info(
        "%s",
        f"emulating AR.Drone 2.0 on {args.bind}: navdata {ports.navdata}, AT {ports.at}, "
        f"control {ports.control}"
        + (f", video {ports.video}" if ports.video is not None else ", no video")
        + (f", FTP {ports.ftp}" if ports.ftp is not None else ", no FTP")
        + (f" and {ports.ftp_media}" if ports.ftp_media is not None else "")
        + (
            f", NatNet command {ports.mocap_command} data {ports.mocap_data} ({_delivery(emulator)})"
            if ports.mocap_command
            else ""
        ),
    )
    stream = status = None
    try:
        if args.foxglove:
            from groundstation.foxglove_live import EmulatorStream, FoxgloveLive

            live = FoxgloveLive(port=args.foxglove_port, name="ardrone-emulator")
            print(f"foxglove: streaming on {live.url}", file=sys.stderr, flush=True)
            stream = EmulatorStream(emulator.truth, live)
            stream.start()
        status = _realtime(args)  # this thread only: the Foxglove and camera workers keep the default policy
        if args.duration is not None:
            server.serve_forever(deadline=time.monotonic() + args.duration)
        else:
            server.serve_forever()
    except KeyboardInterrupt:
        pass  # Ctrl-C is how one stops it: a clean exit
    finally:
        _unrealtime(status)
        server.close()
        if stream is not None:
            stream.close()
    fw = emulator.firmware.counters
    log.info(
        "served %d navdata packets, %d AT commands accepted, %d dropped by sequence, %d video and "
        "%d FTP connections",
        server.sent_navdata,
        fw.accepted,
        fw.dropped_seq,
        server.video_connections,
        server.ftp_connections,
    )
    return 0
