"""Names from input files that end up in paths: reduced to one safe file-name component.

A mission's ``name`` becomes part of the default flight-log path; ``../../../tmp/x`` must not put
the log outside ``out/flights/`` (issue 18), and a control character or a reserved Windows name
must not make the log impossible to open.
"""

from __future__ import annotations

import re

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")
_MAX_LEN = 64


def safe_file_name(name: str, default: str = "mission") -> str:
    """``name`` as a single path component: letters, digits, ``.``, ``_``, ``-`` only, no leading
    dot (no ``..``, no hidden file), at most 64 characters; ``default`` if nothing is left."""
    text = _UNSAFE.sub("_", name).strip("._-")[:_MAX_LEN].strip("._-")
    return text or default
