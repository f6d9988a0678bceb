"""``groundstation configs``: list the shipped missions, controllers, models and drone files.

Each one can be named by its name where a file is expected (``groundstation fly cea2012``,
``--controller high_speed``, ``--model-file cea2013``); ``--show KIND NAME`` prints one.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from groundstation.errors import UserError

KINDS = ("missions", "controllers", "models", "drones")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "configs",
        help="list the shipped missions, controller profiles, models and drone files",
        description="List the configuration files shipped with the package (name them by name).",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    parser.add_argument(
        "--show", nargs=2, metavar=("KIND", "NAME"), help=f"print one shipped file; KIND is one of {KINDS}"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sim_backend.shipped import shipped_dir, shipped_file, shipped_names

    if args.show:
        kind, name = args.show
        if kind not in KINDS:
            raise UserError(f"--show: got kind {kind!r}, expected one of {', '.join(KINDS)}")
        sys.stdout.write(shipped_file(kind, name).read_text(encoding="utf-8"))
        return 0
    listing = {kind: shipped_names(kind) for kind in KINDS}
    if args.json:
        print(json.dumps({k: {"dir": str(shipped_dir(k)), "names": v} for k, v in listing.items()}))
        return 0
    for kind, names in listing.items():
        print(f"{kind:12s} {' '.join(names)}")
    return 0
