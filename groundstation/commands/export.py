"""``groundstation export LOG (--csv [--out DIR] [--filter-internals] | --rosbag2 DIR)``.

CSV: one file per message kind, units in every numeric header, the navdata state word's bits as
named columns, the filter's internals only with ``--filter-internals``; plus the mission YAML when
the log carries it. ROS 2 bag: ``/ardrone/navdata``, ``/cmd_vel``, ``/mocap/pose`` and
``/ardrone/video`` when recorded (``docs/flightlog.md``). Prints each file or topic written, one per
line. A file that is not an MCAP flight log is a user error (exit 2).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from groundstation.commands._args import missing_file_message, output_dir
from groundstation.errors import UserError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "export",
        help="export a flight log (MCAP) to CSV files or a ROS 2 bag",
        description="Export a flight log to CSV files (one per message kind) or a ROS 2 bag.",
    )
    parser.add_argument("log", metavar="LOG", type=Path, help="flight log (.mcap)")
    parser.add_argument("--csv", action="store_true", help="write CSV files (one per message kind)")
    parser.add_argument(
        "--out",
        metavar="DIR",
        type=output_dir,
        default=None,
        help="CSV output directory (default: LOG_csv next to LOG)",
    )
    parser.add_argument(
        "--filter-internals",
        action="store_true",
        help="CSV: also the Kalman filter's state vector, covariance and counters (filter.* columns)",
    )
    parser.add_argument(
        "--rosbag2", metavar="DIR", type=output_dir, help="write a ROS 2 bag (a new directory)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.flightlog import read_flight_log_info
    from groundstation.logexport import export_csv, export_rosbag2

    log: Path = args.log
    if not args.csv and args.rosbag2 is None:
        raise UserError("choose an export format: --csv or --rosbag2 DIR")
    if not log.is_file():
        raise UserError(missing_file_message(log))
    out: Path = args.out
    if out is None and args.csv:  # the default folder is checked as --out is (before any work)
        default = log.with_name(f"{log.stem}_csv")
        try:
            out = output_dir(str(default))
        except argparse.ArgumentTypeError as exc:
            raise UserError(f"--out: {exc}") from None
    if args.rosbag2 is not None and args.rosbag2.exists():
        raise UserError(f"--rosbag2: {args.rosbag2} exists; expected a new directory")
    info = read_flight_log_info(log)  # raises FlightLogError (a UserError) for a non-MCAP file
    if args.csv:
        written = export_csv(log, out, filter_internals=args.filter_internals)
        if info.mission_yaml is not None:
            mission = out / "mission.yaml"
            mission.write_text(info.mission_yaml, encoding="utf-8")
            written.append(mission)
        for path in written:
            print(path)
    if args.rosbag2 is not None:
        counts = export_rosbag2(log, args.rosbag2)
        for topic, count in counts.items():
            print(f"{args.rosbag2}\t{topic}\t{count}")
    if not info.complete:
        logging.getLogger("groundstation.export").warning(
            "warning: %s ends before its footer (the flight did not close the log)", log
        )
    return 0
