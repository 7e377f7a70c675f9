"""Typed configuration helpers.

Configs are frozen dataclasses that sit next to the code they configure. These helpers turn them
into plain dicts (for JSON / YAML files saved beside every artifact) and back, refusing unknown
keys so that a misspelt option is an error rather than a silently ignored default.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from mtrmap.errors import MtrmapError
from mtrmap.fsutil import atomic_write_bytes

T = TypeVar("T")


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass; tuples become lists."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def from_dict(cls: type[T], values: dict[str, Any], *, where: str = "") -> T:
    """Build ``cls`` from ``values``, recursing into nested dataclass fields.

    Raises:
        MtrmapError: for a key ``cls`` does not have (names the valid keys).
    """
    where = where or cls.__name__
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise MtrmapError(
            f"unknown config key(s) {unknown} in {where}; valid keys are {sorted(fields)}"
        )
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in values.items():
        kwargs[name] = _coerce(hints[name], value, f"{where}.{name}")
    return cls(**kwargs)


def _coerce(hint: Any, value: Any, where: str) -> Any:
    """Convert a JSON value to the field's declared type (dataclass, tuple)."""
    if dataclasses.is_dataclass(hint) and isinstance(value, dict):
        return from_dict(hint, value, where=where)
    origin = typing.get_origin(hint)
    if origin is tuple and isinstance(value, list):
        return tuple(value)
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(hint):
            if dataclasses.is_dataclass(arg) and isinstance(value, dict):
                return from_dict(arg, value, where=where)
            if typing.get_origin(arg) is tuple and isinstance(value, list):
                return tuple(value)
    return value


def merge_dicts(base: dict, override: dict) -> dict:
    """``base`` with ``override`` applied, recursing into nested dicts (presets, user files)."""
    out = dict(base)
    for key, value in override.items():
        nested = isinstance(value, dict) and isinstance(out.get(key), dict)
        out[key] = merge_dicts(out[key], value) if nested else value
    return out


def save_config(config: Any, path: str | Path) -> None:
    """Write a config as JSON (or YAML for a ``.yaml`` / ``.yml`` suffix), atomically."""
    path = Path(path)
    data = to_dict(config)
    if path.suffix in (".yaml", ".yml"):
        text = yaml.safe_dump(data, sort_keys=False)
    else:
        text = json.dumps(data, indent=2) + "\n"
    atomic_write_bytes(path, text.encode())


def load_config(cls: type[T], path: str | Path) -> T:
    """Read a config written by :func:`save_config` (JSON or YAML)."""
    path = Path(path)
    if not path.is_file():
        raise MtrmapError(f"config file {path} does not exist")
    text = path.read_text()
    if path.suffix in (".yaml", ".yml"):
        data = yaml.safe_load(text) or {}
    else:
        data = json.loads(text)
    return from_dict(cls, data, where=str(path))
