"""Command-line entry point: ``groundstation [-v|-q] <command> ...``.

Thin by design: each sub-command lives in :mod:`groundstation.commands`. Exit codes: 0 success,
1 runtime failure (a failsafe ended the mission), 2 bad usage or bad input file. A user's mistake
never produces a traceback.

Building the parser imports only the standard library and the command modules' ``register``
functions; each command imports its heavy modules (numpy, scipy, matplotlib, ...) inside ``run``,
so ``--help``, ``--version`` and ``COMMAND --help`` answer at once (a test checks ``sys.modules``).
Diagnostics go through :mod:`logging` on stderr (``-v`` more, ``-q`` less); data goes to stdout.
"""

from __future__ import annotations

import os

# The models' matrices are 2x2 to 12x12: OpenBLAS threads only add contention (a matrix exponential
# was measured 700x slower with threads on a loaded 2-core machine). Before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Sequence
from typing import NoReturn

from groundstation import __version__
from groundstation.errors import MissionFailure, UserError

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage block): ``groundstation CMD: error: ...``, exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="groundstation",
        description="AR.Drone 2.0 ground station: fly missions on a real drone or the emulator.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more diagnostics on stderr (-vv: debug)"
    )
    parser.add_argument(
        "-q",
        "--quiet",
        dest="global_quiet",
        action="count",
        default=0,
        help="warnings and errors only on stderr, no progress bars",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    import groundstation.commands as commands_pkg

    for info in sorted(pkgutil.iter_modules(commands_pkg.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"groundstation.commands.{info.name}")
        module.register(subparsers)
    return parser


def configure_logging(verbose: int, quiet: int) -> None:
    """stderr logging: INFO by default (what long work is doing), DEBUG with -v, WARNING with -q."""
    level = logging.INFO + 10 * (quiet - verbose)
    level = max(logging.DEBUG, min(logging.CRITICAL, level))
    root = logging.getLogger()
    for handler in list(root.handlers):
        if getattr(handler, "_groundstation", False):
            root.removeHandler(handler)
    handler = logging.StreamHandler(sys.stderr)
    fmt = "%(message)s" if verbose == 0 else "%(levelname)s %(name)s: %(message)s"
    handler.setFormatter(logging.Formatter(fmt))
    handler._groundstation = True  # type: ignore[attr-defined]
    root.addHandler(handler)
    logging.getLogger("groundstation").setLevel(level)
    logging.getLogger("sim_backend").setLevel(level)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(list(argv) if argv is not None else None)
    except SystemExit as exc:  # argparse exits 2 on bad usage, 0 on --help
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    configure_logging(args.verbose, args.global_quiet)
    # Imported only now: it pulls in PyYAML, which --help does not need.
    from sim_backend.configfile import ConfigFileError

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
