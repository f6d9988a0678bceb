"""Shipped configuration files, read as package data (``importlib.resources``), never via a checkout.

The vehicle files live here (``sim_backend/configs/models``, ``sim_backend/configs/drones``), the
mission and controller files in ``groundstation/configs``; :func:`resolve_config` is the one rule
that turns what a user or a file wrote into a path:

* an absolute path is itself;
* a bare name (no ``/``, no ``.yaml``) is the shipped file of that name (``cea2013``);
* a relative path is tried against the referring file's folder, then the working directory; the
  old checkout spelling ``configs/<kind>/<name>.yaml`` still names the shipped file.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

from sim_backend.configfile import ConfigFileError

# kind -> the package whose ``configs/<kind>`` folder holds the shipped files
KIND_PACKAGES: dict[str, str] = {
    "models": "sim_backend",
    "drones": "sim_backend",
    "missions": "groundstation",
    "controllers": "groundstation",
}


def shipped_dir(kind: str) -> Path:
    """The folder of shipped ``kind`` files (a real folder: wheels install unzipped)."""
    try:
        package = KIND_PACKAGES[kind]
    except KeyError:
        raise ValueError(f"kind: got {kind!r}, expected one of {sorted(KIND_PACKAGES)}") from None
    return Path(str(importlib.resources.files(package).joinpath("configs", kind)))


def shipped_names(kind: str) -> list[str]:
    folder = shipped_dir(kind)
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def shipped_file(kind: str, name: str) -> Path:
    """The shipped file ``name`` of ``kind``; an unknown name lists the shipped ones."""
    path = shipped_dir(kind) / f"{name}.yaml"
    if not path.is_file():
        shipped = shipped_names(kind)
        raise ConfigFileError(name, "", f"no shipped {kind[:-1]} of that name; shipped: {shipped}")
    return path


def is_bare_name(ref: str | Path) -> bool:
    text = str(ref)
    return "/" not in text and "\\" not in text and not text.endswith((".yaml", ".yml"))


def resolve_config(kind: str, ref: str | Path, base: Path | None = None) -> Path:
    """Turn a reference to a ``kind`` file (name or path) into the path to read."""
    if is_bare_name(ref):
        return shipped_file(kind, str(ref))
    path = Path(ref)
    if path.is_absolute():
        return path
    if base is not None and (base / path).exists():
        return base / path
    if path.exists():
        return path
    parts = path.parts
    if len(parts) >= 3 and parts[-3] == "configs" and parts[-2] == kind:
        legacy = shipped_dir(kind) / parts[-1]
        if legacy.is_file():
            return legacy
    return base / path if base is not None else path
