"""Argparse ``type=`` functions shared by every command: a bad value is exit 2 with one line, at once.

Each factory returns a converter that argparse calls while parsing, so a wrong number, address or
output path is refused before any work starts (argparse prints ``groundstation CMD: error:
argument --opt: ...`` and exits 2). Output paths are checked for what the command will do with
them later: the folder exists and a file can be created in it. Only the standard library is
imported here: building the parser must stay fast (``groundstation --help``).
"""

from __future__ import annotations

import argparse
import ipaddress
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

# The highest standard port any command adds an offset to (AR.Drone control 5559; NatNet 1510/1511).
HIGHEST_STANDARD_PORT = 5559
MAX_PORT = 65535
MAX_PORT_OFFSET = MAX_PORT - HIGHEST_STANDARD_PORT


def _bounds_text(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    parts = []
    if low is not None:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high is not None:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    return " and ".join(parts)


def finite_float(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> Callable[[str], float]:
    """A finite float in ``[low, high]`` (``low_open``/``high_open``: that end excluded)."""
    bounds = _bounds_text(low, high, low_open, high_open)
    expected = f"a finite number {bounds}".strip()

    def convert(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"got {text!r}, expected {expected}") from None
        ok = math.isfinite(value)
        if ok and low is not None:
            ok = value > low if low_open else value >= low
        if ok and high is not None:
            ok = value < high if high_open else value <= high
        if not ok:
            raise argparse.ArgumentTypeError(f"got {text!r}, expected {expected}")
        return value

    convert.__name__ = "number"  # argparse names the type in its "invalid ... value" fallback
    return convert


def int_range(low: int | None = None, high: int | None = None) -> Callable[[str], int]:
    """An integer in ``[low, high]``."""
    bounds = _bounds_text(low, high, False, False)
    expected = f"an integer {bounds}".strip()

    def convert(text: str) -> int:
        try:
            value = int(text, 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"got {text!r}, expected {expected}") from None
        if (low is not None and value < low) or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"got {text!r}, expected {expected}")
        return value

    convert.__name__ = "integer"
    return convert


seed = int_range(0, 2**32 - 1)  # numpy's SeedSequence / default_rng take non-negative seeds
port = int_range(0, MAX_PORT)  # 0: any free port (tests)
port_offset = int_range(0, MAX_PORT_OFFSET)


def ipv4(text: str) -> str:
    """A dotted IPv4 address (the AR.Drone 2.0 speaks IPv4 only); a host name is refused at once."""
    try:
        return str(ipaddress.IPv4Address(text))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"got {text!r}, expected an IPv4 address such as 192.168.1.1"
        ) from None


def _probe_writable(folder: Path) -> str | None:
    """None when a file can be created in ``folder``, else why not (permissions, read-only, procfs)."""
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def output_file(text: str) -> Path:
    """A file the command will write: its folder exists and takes a new file; it is not a folder."""
    path = Path(text)
    if not text:
        raise argparse.ArgumentTypeError("expected a file path, got an empty string")
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a folder, expected a file path")
    folder = path.parent
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise argparse.ArgumentTypeError(f"cannot write {path}: folder {folder} {what}")
    why = _probe_writable(folder)
    if why is not None:
        raise argparse.ArgumentTypeError(f"cannot write {path}: folder {folder}: {why}")
    if path.exists() and not os.access(path, os.W_OK):
        raise argparse.ArgumentTypeError(f"cannot write {path}: permission denied")
    return path


def output_dir(text: str) -> Path:
    """A folder the command will create (if needed) and fill: not a file; its nearest existing
    ancestor is a folder that takes new entries."""
    path = Path(text)
    if not text:
        raise argparse.ArgumentTypeError("expected a folder path, got an empty string")
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} exists and is not a folder")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"cannot create {path}: {existing} is not a folder")
    why = _probe_writable(existing)
    if why is not None:
        raise argparse.ArgumentTypeError(f"cannot write into {path}: {existing}: {why}")
    return path


def input_file(text: str) -> Path:
    """A file the command will read: it exists and is not a folder (its content is checked later)."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} is a folder, expected a file")
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{path}: no such file")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{path} is a device, FIFO or socket, expected a regular file")
    return path


def missing_file_message(path: Path) -> str:
    """Why ``path`` cannot be read as an input file (for paths not checked by :func:`input_file`)."""
    if path.is_dir():
        return f"{path} is a folder, expected a file"
    if path.exists():
        return f"{path} is a device, FIFO or socket, expected a regular file"
    return f"{path}: no such file"


def progress_enabled(args: argparse.Namespace) -> bool:
    """Progress bars on stderr: off with the command's ``--quiet``, the global ``-q``, or when stderr
    is not a terminal (a log file or a pipe gets the log lines only)."""
    if getattr(args, "quiet", False) or getattr(args, "global_quiet", 0):
        return False
    return sys.stderr.isatty()


# The operator console (groundstation.console) options, here so that `--help` imports no web stack.
CONSOLE_DEFAULT_PORT = 8080


def add_console_options(parser: argparse.ArgumentParser, *, switch: bool) -> None:
    """``--console-port`` and ``--console-bind`` (and ``--console`` itself when ``switch``)."""
    if switch:
        parser.add_argument(
            "--console", action="store_true", help="serve the live operator console (docs/console.md)"
        )
    parser.add_argument(
        "--console-port",
        type=port,
        default=CONSOLE_DEFAULT_PORT,
        help=f"console TCP port (default {CONSOLE_DEFAULT_PORT}; 0: any free)",
    )
    parser.add_argument(
        "--console-bind",
        type=ipv4,
        default="127.0.0.1",
        help="console address (default 127.0.0.1; any other needs the printed token to control)",
    )


LOG_COMPRESSIONS = ("none", "zstd", "lz4")


def add_log_compression_option(parser: argparse.ArgumentParser) -> None:
    """``--log-compression`` (fly, console): the flight log's MCAP chunk compression."""
    parser.add_argument(
        "--log-compression",
        choices=LOG_COMPRESSIONS,
        default="none",
        help="the flight log's MCAP chunk compression: none (cheapest per record, the default), "
        "zstd (~3x smaller files) or lz4; every MCAP reader opens all three",
    )
