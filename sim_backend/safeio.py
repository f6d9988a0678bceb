"""Reading an input file the user names: regular files only, never more than a stated size.

``/dev/zero`` as a mission or a capture must be a one-line error, not a MemoryError or a process
that grows until the kernel kills it (issue 18); a FIFO must not block the CLI forever. The file is
opened without following into a device (``O_NONBLOCK`` so a FIFO's open does not wait), checked to
be a regular file with ``fstat`` on the open descriptor (no race with a rename), and read up to the
cap plus one byte so that "too large" is detected without reading the rest.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


class InputFileError(ValueError):
    """An input file that cannot be read within the rules; the message is one line."""


def describe_size(n: int) -> str:
    if n >= 1 << 20:
        return f"{n / (1 << 20):g} MB"
    if n >= 1 << 10:
        return f"{n / (1 << 10):g} kB"
    return f"{n} bytes"


def read_capped(path: str | Path, limit: int) -> bytes:
    """The bytes of regular file ``path``, at most ``limit`` of them; else :class:`InputFileError`."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InputFileError(f"cannot read file ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            kind = "a directory" if stat.S_ISDIR(info.st_mode) else "a device, FIFO or socket"
            raise InputFileError(f"cannot read file: {kind}; expected a regular file")
        if info.st_size > limit:
            raise InputFileError(
                f"file of {describe_size(info.st_size)} is over the {describe_size(limit)} limit"
            )
        chunks: list[bytes] = []
        total = 0
        while total <= limit:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > limit:  # grew while being read
            raise InputFileError(f"file is over the {describe_size(limit)} limit")
        return b"".join(chunks)
    except OSError as exc:
        raise InputFileError(f"cannot read file ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def decode_utf8(data: bytes) -> str:
    """``data`` as UTF-8 text (a UTF-8 BOM is allowed); else :class:`InputFileError` naming the offset."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise InputFileError("file is UTF-16 (it starts with a UTF-16 byte-order mark); expected UTF-8 text")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(
            f"not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start}; expected UTF-8 text"
        ) from None
    return text.removeprefix("\ufeff")
