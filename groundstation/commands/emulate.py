"""``groundstation emulate``: serve an emulated AR.Drone 2.0 on loopback until Ctrl-C or --duration."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from ardrone_proto.natnet import DEFAULT_MULTICAST_GROUP
from groundstation.errors import UserError
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.faults import Blackout, FaultConfig
from sim_backend.server import EmulatorServer
from sim_backend.shipped import resolve_config
from sim_backend.video import VideoConfig


def _blackout(text: str) -> Blackout:
    start, _sep, end = text.partition(":")
    try:
        return Blackout(float(start), float(end))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected START:END seconds, got {text!r} ({exc})") from None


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
    p.add_argument("--bind", default="127.0.0.1", help="address to bind (default loopback)")
    p.add_argument("--model", choices=("physical", "simplified"), default="physical")
    p.add_argument(
        "--model-file",
        help="model parameters: a shipped model or drone name (cea2013, ardrone2_indoor) or a YAML path",
    )
    p.add_argument("--mocap", choices=("natnet", "none"), default="none")
    p.add_argument("--natnet-version", choices=("3.0", "4.1"), default="3.0")
    p.add_argument(
        "--mocap-delivery",
        choices=("multicast", "unicast", "both"),
        default="multicast",
        help="how NatNet frames are sent: multicast to the group (Motive's default; loopback only, TTL 0), "
        "unicast to each client after its MODELDEF request, or both",
    )
    p.add_argument(
        "--mocap-multicast-group",
        default=DEFAULT_MULTICAST_GROUP,
        help=f"NatNet multicast group (default {DEFAULT_MULTICAST_GROUP})",
    )
    p.add_argument("--port-offset", type=int, default=0, help="add N to every port (several drones)")
    p.add_argument("--navdata-port", type=int)
    p.add_argument("--at-port", type=int)
    p.add_argument("--control-port", type=int)
    p.add_argument("--mocap-command-port", type=int)
    p.add_argument("--mocap-data-port", type=int)
    p.add_argument("--video-port", type=int, help="live video TCP port (default 5555 + offset)")
    p.add_argument("--ftp-port", type=int, help="FTP (version.txt) TCP port (default 5551 + offset)")
    p.add_argument("--ftp-media-port", type=int, help="also serve FTP here (a drone's is 21); default off")
    p.add_argument("--no-video", action="store_true", help="do not serve the video stream")
    p.add_argument("--no-ftp", action="store_true", help="do not serve FTP")
    p.add_argument("--video-fps", type=float, default=30.0)
    p.add_argument("--video-header-size", type=int, choices=(64, 68), default=68, help="PaVE header bytes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--battery", type=float, help="initial battery percent")
    p.add_argument("--loss", type=float, default=0.0, help="loss probability on every link")
    p.add_argument("--delay-ms", type=float, default=0.0)
    p.add_argument("--jitter-ms", type=float, default=0.0)
    p.add_argument("--duplicate", type=float, default=0.0)
    p.add_argument("--reorder", type=float, default=0.0)
    p.add_argument("--corrupt", type=float, default=0.0)
    p.add_argument("--blackout", type=_blackout, action="append", default=[], metavar="START:END")
    p.add_argument("--duration", type=float, help="serve for S seconds, then exit 0")
    p.add_argument("--foxglove", action="store_true", help="stream the true state to Foxglove (127.0.0.1)")
    p.add_argument("--foxglove-port", type=int, default=8765, metavar="PORT", help="default 8765")
    p.set_defaults(func=run)


def build_config(args: argparse.Namespace) -> EmulatorConfig:
    try:
        faults = FaultConfig(
            loss=args.loss,
            delay_s=args.delay_ms / 1000.0,
            jitter_s=args.jitter_ms / 1000.0,
            duplicate=args.duplicate,
            reorder=args.reorder,
            corrupt=args.corrupt,
            blackouts=tuple(args.blackout),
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
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration: must be > 0, got {args.duration}")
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
    except (OSError, ValueError) as exc:
        raise UserError(f"cannot bind the emulator's sockets on {args.bind}: {exc}") from None
    print(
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
        file=sys.stderr,
        flush=True,
    )
    stream = None
    try:
        if args.foxglove:
            from groundstation.foxglove_live import EmulatorStream, FoxgloveLive

            live = FoxgloveLive(port=args.foxglove_port, name="ardrone-emulator")
            print(f"foxglove: streaming on {live.url}", file=sys.stderr, flush=True)
            stream = EmulatorStream(emulator.truth, live)
            stream.start()
        if args.duration is not None:
            server.serve_forever(deadline=time.monotonic() + args.duration)
        else:
            server.serve_forever()
    except KeyboardInterrupt:
        pass  # Ctrl-C is how one stops it: a clean exit
    finally:
        server.close()
        if stream is not None:
            stream.close()
    fw = emulator.firmware.counters
    print(
        f"served {server.sent_navdata} navdata packets, {fw.accepted} AT commands accepted, "
        f"{fw.dropped_seq} dropped by sequence, {server.video_connections} video and "
        f"{server.ftp_connections} FTP connections",
        file=sys.stderr,
    )
    return 0
