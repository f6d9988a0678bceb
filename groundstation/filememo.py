"""Validated configs memoised on their file's content (issue 17: a sweep flies thousands of
episodes from the same few YAML files, and PyYAML's pure-Python parser is ~1-2 % of a flight).

The key is ``(realpath, kind, the file's bytes)``: reading a few KB costs microseconds, and an edited
file is parsed again however quickly it was rewritten (an mtime can repeat within a clock tick).
Only successful loads are kept (a bad file raises every time, naming the problem); the values are
frozen dataclasses, so sharing one between flights is safe."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

_MEMO: dict[tuple[str, str, bytes], Any] = {}
_LIMIT = 128


def load_memoised(path: Path, kind: str, load: Callable[[], T]) -> T:
    """``load()`` of ``path``, or the value it gave for the same file content and ``kind``."""
    try:
        key = (os.path.realpath(path), kind, Path(path).read_bytes())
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
