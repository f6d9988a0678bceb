"""Typed, versioned YAML configuration: files into frozen dataclasses, errors with key paths.

Every config file of the project (drones, models, controllers, missions) starts with ``version:``
and is loaded with :func:`load_config`. Unknown keys, wrong types, NaN/Inf, and values rejected by a
dataclass's ``__post_init__`` all raise :class:`ConfigFileError`, whose message names the file, the key
path, the bad value and what was expected. YAML is only ever loaded with ``yaml.safe_load``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from sim_backend.errors import SimError

T = TypeVar("T")


class ConfigFileError(SimError, ValueError):
    """A configuration file that does not validate."""

    def __init__(self, file: str, key_path: str, message: str) -> None:
        where = f"{file}: {key_path}" if key_path else file
        super().__init__(f"{where}: {message}")
        self.file = file
        self.key_path = key_path
        self.detail = message


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file safely; a missing or malformed file is a :class:`ConfigFileError`."""
    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigFileError(file, "", f"cannot read file ({exc.strerror or exc})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigFileError(file, "", f"not valid YAML: {where}{problem}") from None


def load_config(
    path: str | Path, cls: type[T], *, versions: tuple[int, ...] = (1,), section: str | None = None
) -> T:
    """Load ``path`` into dataclass ``cls``; the top-level ``version`` must be one of ``versions``.

    With ``section`` the dataclass is built from that top-level key, and the other top-level keys
    (besides ``version``) are rejected unless they belong to ``cls`` itself.
    """
    file = str(path)
    data = read_yaml(path)
    return config_from_mapping(data, cls, file=file, versions=versions, section=section)


def config_from_mapping(
    data: Any,
    cls: type[T],
    *,
    file: str,
    versions: tuple[int, ...] = (1,),
    section: str | None = None,
) -> T:
    if not isinstance(data, Mapping):
        raise ConfigFileError(file, "", f"expected a mapping at the top level, got {_show(data)}")
    if "version" not in data:
        raise ConfigFileError(file, "version", f"missing; expected one of {list(versions)}")
    version = data["version"]
    if isinstance(version, bool) or version not in versions:
        raise ConfigFileError(file, "version", f"got {_show(version)}, expected one of {list(versions)}")
    body = {k: v for k, v in data.items() if k != "version"}
    if section is not None:
        extra = sorted(str(k) for k in body if k != section)
        if extra:
            raise ConfigFileError(file, extra[0], f"unknown key; expected only {section!r}")
        if section not in body:
            raise ConfigFileError(file, section, "missing")
        return typing.cast(T, build(cls, body[section], file=file, path=section))
    return typing.cast(T, build(cls, body, file=file, path=""))


def build(tp: Any, value: Any, *, file: str, path: str) -> Any:
    """Convert plain YAML data ``value`` into type ``tp``, checking as it goes."""
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _build_dataclass(tp, value, file=file, path=path)
    if origin is typing.Union or origin is types.UnionType:
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors: list[ConfigFileError] = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return build(arg, value, file=file, path=path)
            except ConfigFileError as exc:
                errors.append(exc)
        if len(errors) == 1:
            raise errors[0]
        raise ConfigFileError(file, path, f"got {_show(value)}, expected {_type_name(tp)}")
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value not in choices or isinstance(value, bool) != isinstance(choices[0], bool):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected one of {list(choices)}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, list | tuple):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected a list")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigFileError(file, path, f"got {len(value)} items, expected exactly {len(args)}")
            items = [
                build(a, v, file=file, path=f"{path}[{i}]")
                for i, (a, v) in enumerate(zip(args, value, strict=True))
            ]
        else:
            item_tp = args[0] if args else Any
            items = [build(item_tp, v, file=file, path=f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict or (origin is Mapping):
        if not isinstance(value, Mapping):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected a mapping")
        key_tp, val_tp = typing.get_args(tp) or (str, Any)
        return {
            build(key_tp, k, file=file, path=path): build(val_tp, v, file=file, path=_join(path, k))
            for k, v in value.items()
        }
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected an integer")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected a number")
        number = float(value)
        if not math.isfinite(number):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected a finite number")
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected a string")
        return value
    if isinstance(tp, type) and issubclass(tp, Path):
        if not isinstance(value, str):
            raise ConfigFileError(file, path, f"got {_show(value)}, expected a file path")
        return Path(value)
    raise TypeError(f"config type {tp!r} at {path!r} is not supported")  # our own misuse


def _build_dataclass(cls: type, value: Any, *, file: str, path: str) -> Any:
    if not isinstance(value, Mapping):
        raise ConfigFileError(file, path or "(top)", f"got {_show(value)}, expected a mapping")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for key in value:
        if key not in fields:
            expected = ", ".join(sorted(fields))
            raise ConfigFileError(file, _join(path, key), f"unknown key; expected one of: {expected}")
    kwargs: dict[str, Any] = {}
    for name, field in fields.items():
        key_path = _join(path, name)
        if name in value:
            kwargs[name] = build(hints[name], value[name], file=file, path=key_path)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise ConfigFileError(file, key_path, f"missing; expected {_type_name(hints[name])}")
    try:
        return cls(**kwargs)
    except ConfigFileError:
        raise
    except (ValueError, TypeError) as exc:
        # __post_init__ says which field with "field: message" when it can.
        text = str(exc)
        head, sep, rest = text.partition(": ")
        if sep and head in fields:
            raise ConfigFileError(file, _join(path, head), rest) from None
        raise ConfigFileError(file, path or "(top)", text) from None


def _join(path: str, key: object) -> str:
    return f"{path}.{key}" if path else str(key)


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return str(tp).replace("typing.", "")
