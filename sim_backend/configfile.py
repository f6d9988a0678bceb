"""Typed, versioned YAML configuration: files into frozen dataclasses, errors with key paths.

Every config file of the project (drones, models, controllers, missions) starts with ``version:``
and is loaded with :func:`load_config`. Unknown keys, wrong types, NaN/Inf, and values rejected by a
dataclass's ``__post_init__`` all raise :class:`ConfigFileError`, whose message names the file, the key
path, the bad value and what was expected. YAML is only ever loaded with ``yaml.safe_load``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from sim_backend.errors import SimError
from sim_backend.safeio import InputFileError, decode_utf8, read_capped

T = TypeVar("T")


class ConfigFileError(SimError, ValueError):
    """A configuration file that does not validate."""

    def __init__(self, file: str, key_path: str, message: str) -> None:
        where = f"{file}: {key_path}" if key_path else file
        super().__init__(f"{where}: {message}")
        self.file = file
        self.key_path = key_path
        self.detail = message


# Limits of what a config file may be (issue 18): no shipped file is over 20 kB, nests deeper than
# 6 levels or uses an alias; an alias bomb (~1 kB that expands to 10^9 nodes) must be refused before
# anything walks the expanded tree.
MAX_YAML_BYTES = 4 << 20
MAX_YAML_DEPTH = 64
MAX_YAML_EXPANDED_NODES = 200_000
MAX_YAML_INT_DIGITS = 30

# YAML 1.2 core schema floats that YAML 1.1 (PyYAML) reads as strings: ``1e9``, ``-2E-3``.
_FLOAT_12 = re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


class _Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with duplicate keys refused, an alias-expansion budget, a depth limit,
    bounded integers and YAML 1.2 exponent floats."""

    def compose_document(self) -> Any:
        node = super().compose_document()
        _check_tree(node)
        return node

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if isinstance(key_node, yaml.ScalarNode):
                    key = (key_node.tag, key_node.value)
                    if key in seen:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"duplicate key {_clip(key_node.value)}", key_node.start_mark
                        )
                    seen.add(key)
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node: Any) -> Any:
        digits = str(node.value).lstrip("+-").replace("_", "")
        if len(digits) > MAX_YAML_INT_DIGITS:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"integer of {len(digits)} digits, at most {MAX_YAML_INT_DIGITS}",
                node.start_mark,
            )
        return super().construct_yaml_int(node)


_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789"))


def _check_tree(root: Any) -> None:
    """Refuse a node graph deeper than ``MAX_YAML_DEPTH`` or whose expansion (aliases counted every
    time they are used) exceeds ``MAX_YAML_EXPANDED_NODES``; iterative, linear in the graph."""
    if root is None:
        return
    # Expanded size of each distinct node, computed children-first (post-order, no recursion).
    size: dict[int, int] = {}
    stack: list[tuple[Any, int, bool]] = [(root, 1, False)]
    on_path: set[int] = set()
    while stack:
        node, depth, done = stack.pop()
        if depth > MAX_YAML_DEPTH:
            raise yaml.constructor.ConstructorError(
                None, None, f"nested deeper than {MAX_YAML_DEPTH} levels", node.start_mark
            )
        children = _children(node)
        if done:
            on_path.discard(id(node))
            total = 1 + sum(size[id(c)] for c in children)
            if total > MAX_YAML_EXPANDED_NODES:
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"aliases expand past {MAX_YAML_EXPANDED_NODES} nodes (an alias bomb?)",
                    node.start_mark,
                )
            size[id(node)] = total
            continue
        if id(node) in size:
            continue
        if id(node) in on_path:
            raise yaml.constructor.ConstructorError(None, None, "recursive alias", node.start_mark)
        on_path.add(id(node))
        stack.append((node, depth, True))
        stack.extend((c, depth + 1, False) for c in children if id(c) not in size)


def _children(node: Any) -> list[Any]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _clip(text: object, limit: int = 60) -> str:
    shown = repr(text) if len(str(text)) <= limit else repr(str(text)[:limit]) + "..."
    return shown


def read_yaml_text(path: str | Path) -> str:
    """The text of a config file: a regular file of at most ``MAX_YAML_BYTES``, in UTF-8."""
    try:
        return decode_utf8(read_capped(path, MAX_YAML_BYTES))
    except InputFileError as exc:
        raise ConfigFileError(str(path), "", str(exc)) from None


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file safely; a missing, oversized, non-regular, non-UTF-8 or malformed file is a
    :class:`ConfigFileError` (one line, exit 2 in the CLI)."""
    file = str(path)
    text = read_yaml_text(path)
    try:
        return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: safe
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigFileError(file, "", f"not valid YAML: {where}{str(problem)[:200]}") from None
    except RecursionError:
        deep = f"not valid YAML: nested deeper than {MAX_YAML_DEPTH} levels"
        raise ConfigFileError(file, "", deep) from None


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
        if any(ch < " " and ch not in "\t\n" for ch in value) or "\x7f" in value:
            # A NUL or control character breaks file names and terminals alike.
            raise ConfigFileError(file, path, f"got {_show(value)}, expected text without control characters")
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
    """A short picture of ``value``; never the ``repr`` of a whole container (which may be huge)."""
    if isinstance(value, str | bytes):
        text = repr(value[:60])
    elif isinstance(value, Mapping):
        return f"a mapping of {len(value)} keys"
    elif isinstance(value, list | tuple):
        return f"a list of {len(value)} items"
    elif isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return "an integer of over 60 digits"
    else:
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
