"""Command-line entry point: ``groundstation <command> ...``.

Thin by design: each sub-command lives in :mod:`groundstation.commands`. Exit codes: 0 success,
1 runtime failure (a failsafe ended the mission), 2 bad usage or bad input file. A user's mistake
never produces a traceback.
"""

from __future__ import annotations

import os

# The models' matrices are 2x2 to 12x12: OpenBLAS threads only add contention (a matrix exponential
# was measured 700x slower with threads on a loaded 2-core machine). Before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from groundstation import __version__
from groundstation.errors import MissionFailure, UserError
from sim_backend.configfile import ConfigFileError

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="groundstation",
        description="AR.Drone 2.0 ground station: fly missions on a real drone or the emulator.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    import groundstation.commands as commands_pkg

    for info in sorted(pkgutil.iter_modules(commands_pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"groundstation.commands.{info.name}")
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(list(argv) if argv is not None else None)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 on --help
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except (UserError, ConfigFileError) as exc:
        print(f"groundstation {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except MissionFailure as exc:
        print(f"groundstation {args.command}: mission failed: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"groundstation {args.command}: interrupted", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
