"""``groundstation export LOG --csv [--out DIR]``: a flight log's channels as CSV files.

One CSV per channel (nested payload fields become dotted column names), plus the mission YAML when
the log carries it. Prints each file written, one per line. A file that is not an MCAP flight log
is a user error (exit 2).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from groundstation.commands._args import output_dir
from groundstation.errors import UserError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "export",
        help="export a flight log (MCAP) to CSV",
        description="Export a flight log to one CSV file per channel.",
    )
    parser.add_argument("log", metavar="LOG", type=Path, help="flight log (.mcap)")
    parser.add_argument("--csv", action="store_true", help="write CSV files (one per channel)")
    parser.add_argument(
        "--out",
        metavar="DIR",
        type=output_dir,
        default=None,
        help="output directory (default: LOG_csv next to LOG)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.flightlog import export_csv, read_flight_log_info

    log: Path = args.log
    if not args.csv:
        raise UserError("choose an export format: --csv")
    if not log.is_file():
        raise UserError(f"{log}: no such file")
    out: Path = args.out
    if out is None:  # the default folder is checked as --out is (before any work)
        default = log.with_name(f"{log.stem}_csv")
        try:
            out = output_dir(str(default))
        except argparse.ArgumentTypeError as exc:
            raise UserError(f"--out: {exc}") from None
    info = read_flight_log_info(log)  # raises FlightLogError (a UserError) for a non-MCAP file
    written = export_csv(log, out)
    if info.mission_yaml is not None:
        mission = out / "mission.yaml"
        mission.write_text(info.mission_yaml, encoding="utf-8")
        written.append(mission)
    for path in written:
        print(path)
    if not info.complete:
        logging.getLogger("groundstation.export").warning(
            "warning: %s ends before its footer (the flight did not close the log)", log
        )
    return 0
