"""``groundstation replay LOG [--controller PROFILE]``: re-fly a log's inputs, report what changed.

Feeds the log's recorded navdata and mocap, with their receive times, and its control-tick times
through the link, estimator, supervisor and controller (``groundstation/replay.py``), then compares
the replayed /commands, /references, /estimate, /fsm and /tick messages with the logged ones. Prints
one JSON line per channel (counts, identical messages, the first difference, the largest absolute
difference per numeric field) and a summary line. Exit 0 when everything is identical, 1 when the
outputs differ (a controller change shows here), 2 for a bad log or profile.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from groundstation.commands._args import missing_file_message
from groundstation.errors import UserError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "replay",
        help="replay a flight log through estimator, supervisor and controller; report differences",
        description="Feed a log's recorded navdata, mocap and tick times through the flight stack and "
        "compare the replayed commands with the logged ones.",
    )
    parser.add_argument("log", metavar="LOG", type=Path, help="flight log (.mcap) written by fly")
    parser.add_argument(
        "--controller", metavar="PROFILE", help="controller profile name or path (default: the one logged)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from groundstation.replay import replay

    if not args.log.is_file():
        raise UserError(missing_file_message(args.log))
    result = replay(args.log, args.controller)
    for diff in result.diffs:
        row = dataclasses.asdict(diff)
        row["same"] = diff.same
        print(json.dumps(row, default=str))
    summary = {
        "profile": result.profile,
        "identical": result.identical,
        "log_exhausted": result.exhausted,
        "completed": result.report.get("completed") if result.report else None,
    }
    print(json.dumps(summary))
    return 0 if result.identical else 1
