"""``groundstation video --drone-ip IP [--port-offset N] [--camera front|bottom] --record FILE.mp4
[--duration S]``: record the drone's live video (TCP 5555) to MP4, without re-encoding.

``--camera`` first sets ``video:video_channel`` through the config channel (a short link session;
fly nobody else's drone with it). Progress (frames, fps, dropped) goes to stderr when it is a
terminal; the stream's statistics are printed as one JSON line on stdout at the end. Exit 0 when
frames were recorded, 1 when none came (no drone, no video), 2 for bad options.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import sys
import time
from pathlib import Path
from typing import Any

from ardrone_proto.constants import AT_PORT, DRONE_DEFAULT_IP, NAVDATA_PORT, VIDEO_PORT
from groundstation.errors import UserError
from groundstation.video import CAMERAS, VideoClient, VideoClientConfig, check_video_path, switch_camera


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "video",
        help="record the drone's live video to MP4 (no re-encode)",
        description="Record the AR.Drone 2.0's live H.264 video (TCP 5555, PaVE) to an MP4 file.",
    )
    parser.add_argument(
        "--drone-ip", default=DRONE_DEFAULT_IP, help=f"drone address (default {DRONE_DEFAULT_IP})"
    )
    parser.add_argument(
        "--port-offset", type=int, default=0, help="added to every port (several emulators side by side)"
    )
    parser.add_argument("--camera", choices=tuple(CAMERAS), help="switch to this camera first")
    parser.add_argument("--record", type=Path, required=True, metavar="FILE.mp4", help="MP4 file to write")
    parser.add_argument("--duration", type=float, help="seconds to record (default: until Ctrl-C)")
    parser.add_argument(
        "--no-decode", action="store_true", help="only record (no decode, no latency figures)"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.set_defaults(func=run)


def _check(args: argparse.Namespace) -> None:
    try:
        ipaddress.ip_address(args.drone_ip)
    except ValueError:
        raise UserError(f"--drone-ip: expected an IPv4 address, got {args.drone_ip!r}") from None
    if not 0 <= args.port_offset <= 60000:
        raise UserError(f"--port-offset: expected 0..60000, got {args.port_offset}")
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration: expected a number of seconds > 0, got {args.duration}")
    check_video_path(args.record, "--record")


def run(args: argparse.Namespace) -> int:
    _check(args)
    offset = args.port_offset
    if args.camera is not None:
        acked = switch_camera(
            args.drone_ip, args.camera, navdata_port=NAVDATA_PORT + offset, at_port=AT_PORT + offset
        )
        if not acked:
            print(
                f"groundstation video: the drone did not acknowledge the {args.camera} camera",
                file=sys.stderr,
            )
    config = VideoClientConfig(host=args.drone_ip, port=VIDEO_PORT + offset, decode=not args.no_decode)
    client = VideoClient(config, record=args.record)
    progress = sys.stderr if (not args.quiet and sys.stderr.isatty()) else None
    start = time.monotonic()
    try:
        client.start()
        last_print = start
        while args.duration is None or time.monotonic() - start < args.duration:
            time.sleep(0.1)
            if progress is not None and time.monotonic() - last_print >= 1.0:
                last_print = time.monotonic()
                st = client.stats
                print(
                    f"\r{st.accepted} frames, {st.fps:.1f} fps, {st.dropped} dropped, "
                    f"{st.reconnects} reconnects",
                    end="",
                    file=progress,
                    flush=True,
                )
    except KeyboardInterrupt:
        pass  # Ctrl-C ends the recording; the file is still finished
    finally:
        client.close()
        if progress is not None:
            print(file=progress)
    summary = client.stats.summary()
    summary["recorded_frames"] = client.recorder.frames if client.recorder is not None else 0
    summary["file"] = str(args.record)
    print(json.dumps(summary))
    if summary["recorded_frames"] == 0:
        why = client.errors[-1] if client.errors else "no H.264 frame came"
        print(f"groundstation video: nothing recorded ({why})", file=sys.stderr)
        return 1
    return 0
