"""Validated configs memoised on their file's identity (issue 17: a sweep flies thousands of
episodes from the same few YAML files, and PyYAML's pure-Python parser is ~2 % of a flight).

The key is ``(realpath, mtime_ns, size, kind)``: an edited file is read again. Only successful loads
are kept (a bad file raises every time, naming the problem); the values are frozen dataclasses, so
sharing one between flights is safe."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

_MEMO: dict[tuple[str, int, int, str], Any] = {}
_LIMIT = 128


def load_memoised(path: Path, kind: str, load: Callable[[], T]) -> T:
    """``load()`` of ``path``, or the value it gave for the same unchanged file and ``kind``."""
    try:
        stat = os.stat(path)
        key = (os.path.realpath(path), stat.st_mtime_ns, stat.st_size, kind)
    except (OSError, TypeError, ValueError):
        return load()  # its error names the problem
    if key in _MEMO:
        value: T = _MEMO[key]
        return value
    value = load()
    if len(_MEMO) >= _LIMIT:
        _MEMO.clear()
    _MEMO[key] = value
    return value
