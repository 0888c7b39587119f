"""Typed, validated configuration from plain YAML data.

A configuration is a tree of frozen dataclasses. :func:`from_data` turns a dict (from
YAML) into that tree and rejects, with one :class:`~tsrsim.errors.ScenarioError` naming
the file, the key path and what was expected:

* unknown keys (with the allowed ones listed),
* wrong types (``"abc"`` where a number is expected, ``1.5`` for an integer, ...),
* missing values (a field with no default),
* out-of-range numbers (bounds from the field's metadata: ``gt``, ``ge``, ``lt``, ``le``),
* values outside a ``Literal`` set.

Field metadata ``doc`` is the documentation of the key (used by ``tsrsim validate``).
"""
from __future__ import annotations

import dataclasses
import reprlib
import math
import re
import types
from typing import Any, Literal, Union, get_args, get_origin, get_type_hints

from tsrsim.errors import ScenarioError

_MISSING = dataclasses.MISSING
_YAML12_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)")


_REPR = reprlib.Repr()
_REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxtuple, _REPR.maxdict, _REPR.maxlevel = 40, 40, 4, 4, 4, 2
EXCERPT_CHARS = 60


def excerpt(value) -> str:
    """A short ``repr`` of ``value`` for an error message (at most about EXCERPT_CHARS
    characters, never the whole of a large value)."""
    text = _REPR.repr(value)
    return text if len(text) <= EXCERPT_CHARS else text[:EXCERPT_CHARS - 3] + "..."


def spec(default=_MISSING, *, doc: str = "", default_factory=_MISSING, **bounds):
    """A dataclass field with documentation and numeric bounds (gt, ge, lt, le, len)."""
    md = {"doc": doc, **bounds}
    if default_factory is not _MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=md)
    return dataclasses.field(default=default, metadata=md)


def _type_name(tp) -> str:
    origin = get_origin(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in get_args(tp))
    if origin in (tuple, list):
        args = get_args(tp)
        inner = args[0] if args else Any
        return f"a list of {_type_name(inner).removeprefix('a ').removeprefix('an ')}s"
    if origin in (Union, types.UnionType):
        return " or ".join("null" if a is type(None) else _type_name(a) for a in get_args(tp))
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    if origin is dict or tp is dict:
        return "a mapping"
    return str(tp)


def _check_bounds(value, md: dict, source: str, key: str) -> None:
    vals = value if isinstance(value, tuple) else (value,)
    n = md.get("len")
    if n is not None and isinstance(value, tuple) and len(value) != n:
        raise ScenarioError(source, key, f"expected a list of {n} values, got {len(value)}")
    for v in vals:
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if "gt" in md and not v > md["gt"]:
            why = f" ({md['gt_why']})" if md.get("gt_why") else ""
            raise ScenarioError(source, key, f"expected a value > {md['gt']}{why}, got {v}")
        if "ge" in md and not v >= md["ge"]:
            why = f" ({md['ge_why']})" if md.get("ge_why") else ""
            raise ScenarioError(source, key, f"expected a value >= {md['ge']}{why}, got {v}")
        if "lt" in md and not v < md["lt"]:
            why = f" ({md['lt_why']})" if md.get("lt_why") else ""
            raise ScenarioError(source, key, f"expected a value < {md['lt']}{why}, got {v}")
        if "le" in md and not v <= md["le"]:
            why = f" ({md['le_why']})" if md.get("le_why") else ""
            raise ScenarioError(source, key, f"expected a value <= {md['le']}{why}, got {v}")


def _convert(tp, value, source: str, key: str):
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(a, value, source, key)
            except ScenarioError as exc:
                errors.append(exc)
        if len(errors) == 1:
            raise errors[0]
        raise ScenarioError(source, key, f"expected {_type_name(tp)}, got {excerpt(value)}")
    if dataclasses.is_dataclass(tp):
        if value is None:  # 'controller:' with nothing after it, or '--set controller='
            raise ScenarioError(source, key, "expected a mapping of keys, got nothing (null); "
                                             "leave the key out to keep its defaults")
        return from_data(tp, value, source, key)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ScenarioError(source, key, f"expected true or false, got {excerpt(value)}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ScenarioError(source, key, f"expected an integer, got {excerpt(value)}")
    if tp is float:
        if isinstance(value, str) and _YAML12_FLOAT.fullmatch(value.strip()):
            value = float(value)  # PyYAML (YAML 1.1) reads 1e-9 as a string; YAML 1.2 as a number
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            f = float(value)
            if not math.isfinite(f):
                raise ScenarioError(source, key, f"expected a finite number, got {excerpt(value)}")
            return f
        raise ScenarioError(source, key, f"expected a number, got {excerpt(value)}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ScenarioError(source, key, f"expected a string, got {excerpt(value)}")
    if origin is Literal:
        if value in get_args(tp):
            return value
        raise ScenarioError(source, key, f"expected {_type_name(tp)}, got {excerpt(value)}")
    if origin is tuple:
        args = get_args(tp)
        inner = args[0] if args else Any
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(source, key, f"expected {_type_name(tp)}, got {excerpt(value)}")
        return tuple(_convert(inner, v, source, f"{key}[{i}]") for i, v in enumerate(value))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ScenarioError(source, key, f"expected a mapping, got {excerpt(value)}")
        args = get_args(tp)
        vt = args[1] if len(args) == 2 else Any
        return {str(k): _convert(vt, v, source, f"{key}.{k}") for k, v in value.items()}
    raise TypeError(f"unsupported config type {tp!r} at {key}")  # a bug in a schema


def from_data(cls, data, source: str = "", prefix: str = "", *, given: dict | None = None,
              also: tuple[str, ...] = ()):
    """Build the dataclass ``cls`` from ``data`` (a dict), validating every key.

    ``given``: values of fields built by the caller (the ``block`` fields, which ``data`` does
    not hold); ``also``: further key names the caller took out of ``data`` (named in the
    message for an unknown key)."""
    where = prefix or "(top level)"
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(source, where, f"expected a mapping, got {excerpt(data)}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and not f.metadata.get("block")}
    unknown = [k for k in data if k not in fields]
    if unknown:
        k = unknown[0]
        raise ScenarioError(
            source,
            f"{prefix}.{k}" if prefix else str(k),
            f"unknown key; expected one of: {', '.join([*fields, *also])}",
        )
    kwargs = dict(given or {})
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            value = _convert(hints[name], data[name], source, key)
            _check_bounds(value, f.metadata, source, key)
            kwargs[name] = value
        elif f.default is _MISSING and f.default_factory is _MISSING:
            raise ScenarioError(source, key, f"missing value; expected {_type_name(hints[name])}")
    try:
        obj = cls(**kwargs)
    except ValueError as exc:  # cross-field checks in __post_init__
        raise ScenarioError(source, prefix, str(exc)) from None
    return obj


def to_data(obj) -> Any:
    """The plain-data (YAML-ready) form of a config tree."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_data(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple):
        return [to_data(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_data(v) for k, v in obj.items()}
    return obj


def describe(cls, prefix: str = "") -> list[tuple[str, str, Any, str]]:
    """(key path, type, default, doc) for every key of ``cls``, depth first."""
    rows = []
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.metadata.get("block"):
            continue
        key = f"{prefix}.{f.name}" if prefix else f.name
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            rows.append((key, "mapping", None, f.metadata.get("doc", "")))
            rows.extend(describe(tp, key))
            continue
        args = get_args(tp) if get_origin(tp) is dict else ()
        if len(args) == 2 and dataclasses.is_dataclass(args[1]):  # a mapping of names to blocks
            rows.append((key, "mapping", {}, f.metadata.get("doc", "")))
            rows.extend(describe(args[1], f"{key}.<name>"))
            continue
        if f.default is not _MISSING:
            default = f.default
        elif f.default_factory is not _MISSING:
            default = to_data(f.default_factory())
        else:
            default = "(required)"
        rows.append((key, _type_name(tp), default, f.metadata.get("doc", "")))
    return rows
