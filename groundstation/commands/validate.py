"""``groundstation validate FILE``: check a mission, controller, model or drone file.

The kind of file is its top-level ``kind:`` (``mission``, ``controller``, ``model``, ``drone``,
``step_experiment``) when it has one, else it is told by its keys:

* ``checkpoints`` -> mission (:func:`groundstation.mission.load_mission`);
* ``planner``, ``midlevel``, ``fsm``, ``estimator`` or ``control_period_s`` -> controller profile;
* ``x`` and ``y`` (the per-axis maps and LTI blocks) -> simplified model (``configs/models``);
* ``mass``, ``propulsion`` or ``drag`` -> physical drone model (``configs/drones``);
* ``steps`` -> identification step experiment (:func:`groundstation.identify.load_step_experiment`).

Prints ``FILE: ok`` and exits 0 when the file validates; otherwise the loader's ConfigFileError
(file, key path, value, what was expected) reaches the CLI, which prints it on one line, exit 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from groundstation.control.controller import ControllerProfile
from groundstation.identify import load_step_experiment
from groundstation.mission import load_mission
from sim_backend.configfile import ConfigFileError, config_from_mapping, read_yaml
from sim_backend.models.physical import PhysicalParams
from sim_backend.models.simplified import SimplifiedParams

KINDS = ("mission", "controller", "model", "drone", "step_experiment")


def detect_kind(data: Any, file: str) -> str:
    """The file's kind from ``kind:`` or from its keys (see the module docstring)."""
    if not isinstance(data, Mapping):
        raise ConfigFileError(file, "", f"expected a mapping at the top level, got {type(data).__name__}")
    if "kind" in data:
        kind = data["kind"]
        if kind not in KINDS:
            raise ConfigFileError(file, "kind", f"got {kind!r}, expected one of {list(KINDS)}")
        return str(kind)
    keys = set(data)
    if "checkpoints" in keys:
        return "mission"
    if keys & {"planner", "midlevel", "fsm", "estimator", "control_period_s"}:
        return "controller"
    if {"x", "y"} <= keys:
        return "model"
    if keys & {"mass", "propulsion", "drag"}:
        return "drone"
    if "steps" in keys:
        return "step_experiment"
    raise ConfigFileError(
        file,
        "",
        "cannot tell the kind of file; expected a 'kind:' key (one of "
        f"{list(KINDS)}) or the keys of one (checkpoints / planner / x and y / mass)",
    )


def _without_kind(data: Mapping[str, Any]) -> dict[str, Any]:
    # Model and drone schemas (sim_backend) have no 'kind' field; it is ours, for detection only.
    return {k: v for k, v in data.items() if k != "kind"}


def validate_file(path: Path) -> str:
    """Validate ``path``; returns its kind, raises :class:`ConfigFileError` when it is invalid."""
    file = str(path)
    data = read_yaml(path)
    kind = detect_kind(data, file)
    loaders: dict[str, Callable[[], object]] = {
        "mission": lambda: load_mission(path),
        "controller": lambda: config_from_mapping(data, ControllerProfile, file=file),
        "model": lambda: config_from_mapping(_without_kind(data), SimplifiedParams, file=file),
        "drone": lambda: config_from_mapping(_without_kind(data), PhysicalParams, file=file),
        "step_experiment": lambda: load_step_experiment(path),
    }
    loaders[kind]()
    return kind


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "validate",
        help="check a mission, controller, model or drone file",
        description="Validate a configuration file; its kind comes from 'kind:' or from its keys.",
    )
    parser.add_argument("file", metavar="FILE", type=Path, help="YAML file to check")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    path: Path = args.file
    validate_file(path)
    print(f"{path}: ok")
    return 0
