"""``groundstation validate FILE``: check a mission, controller, model or drone file.

The kind of file is its top-level ``kind:`` (``mission``, ``controller``, ``model``, ``drone``,
``step_experiment``) when it has one, else it is told by its keys:

* ``checkpoints`` -> mission (:func:`groundstation.mission.load_mission`);
* ``planner``, ``midlevel``, ``fsm``, ``estimator`` or ``control_period_s`` -> controller profile;
* ``x`` and ``y`` (the per-axis maps and LTI blocks) -> simplified model (``configs/models``);
* ``mass``, ``propulsion`` or ``drag`` -> physical drone model (``configs/drones``);
* ``steps`` -> identification step experiment (:func:`groundstation.identify.load_step_experiment`).

Every file a file refers to is resolved and validated too (a mission's ``controller`` and
``design_model``, a profile's ``design_model``, a step experiment's ``design_model``): a broken
reference is reported as ``FILE: KEY: 'REF': why``, naming the referring file and key.

Prints ``FILE: ok`` and exits 0 when the file validates; otherwise the loader's ConfigFileError
(file, key path, value, what was expected) reaches the CLI, which prints it on one line, exit 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

KINDS = ("mission", "controller", "model", "drone", "step_experiment")


def detect_kind(data: Any, file: str) -> str:
    from sim_backend.configfile import ConfigFileError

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


def _check_reference(file: str, key: str, ref: str | Path, kind: str, base: Path | None) -> None:
    """Resolve ``ref`` (a ``kind`` file named at ``key`` of ``file``) and validate what it names."""
    from groundstation.control.controller import ControllerProfile
    from sim_backend.configfile import ConfigFileError, load_config
    from sim_backend.models.simplified import load_simplified_params
    from sim_backend.shipped import resolve_config

    try:
        path = resolve_config(kind, ref, base=base)
        if not path.is_file():
            raise ConfigFileError(str(path), "", "no such file")
        if kind == "controllers":
            profile = load_config(path, ControllerProfile)
            if profile.design_model:
                _check_reference(str(path), "design_model", profile.design_model, "models", path.parent)
        else:
            load_simplified_params(path)
    except ConfigFileError as exc:
        raise ConfigFileError(file, key, f"{str(ref)!r}: {exc}") from None


def validate_file(path: Path) -> str:
    """Validate ``path`` and the files it refers to; returns its kind, raises
    :class:`ConfigFileError` when it or a reference is invalid."""
    from groundstation.control.controller import ControllerProfile
    from groundstation.identify import load_step_experiment
    from groundstation.mission import load_mission
    from sim_backend.configfile import config_from_mapping, read_yaml
    from sim_backend.models.physical import PhysicalParams
    from sim_backend.models.simplified import SimplifiedParams

    file = str(path)
    data = read_yaml(path)
    kind = detect_kind(data, file)
    base = path.resolve().parent

    def mission() -> None:
        m = load_mission(path)
        _check_reference(file, "controller", m.controller, "controllers", base)
        _check_reference(file, "design_model", m.design_model, "models", base)

    def controller() -> None:
        profile = config_from_mapping(data, ControllerProfile, file=file)
        if profile.design_model:
            _check_reference(file, "design_model", profile.design_model, "models", base)

    def step_experiment() -> None:
        experiment = load_step_experiment(path)
        _check_reference(file, "design_model", experiment.design_model, "models", base)

    loaders: dict[str, Callable[[], object]] = {
        "mission": mission,
        "controller": controller,
        "model": lambda: config_from_mapping(_without_kind(data), SimplifiedParams, file=file),
        "drone": lambda: config_from_mapping(_without_kind(data), PhysicalParams, file=file),
        "step_experiment": step_experiment,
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
