"""Type and range checks of frozen config dataclasses, for values from TOML, JSON or code.

A config read from a file is checked before any work starts: every field has its
annotated type (``int`` not ``float`` or ``bool``; ``float`` finite, an ``int`` accepted),
tuples have their length and element types, nested configs are checked in turn, and each
field's declared choices and bounds hold (:func:`nova_data.config.settings.setting`).
Errors name the key: ``record.depth.width``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

from nova_data.errors import ConfigError

__all__ = [
    "check_config",
    "check_declared",
    "check_field",
    "check_setting",
    "check_value",
]


def check_value(value: Any, hint: Any, key: str) -> None:
    """ConfigError naming ``key`` unless ``value`` has the annotated type ``hint`` (bool,
    int, float, str, tuples, a config dataclass; ``X | None``: None or an X)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        kinds = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(kinds) < len(typing.get_args(hint)):
            return
        hint, origin = kinds[0], typing.get_origin(kinds[0])
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: {value!r} is not true or false")
    elif hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: {value!r} is not an integer")
    elif hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: {value!r} is not a number")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: {value!r} is not a finite number")
    elif hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: {value!r} is not a string")
    elif origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, tuple):
            raise ConfigError(f"{key}: {value!r} is not a list")
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif len(args) != len(value):
            raise ConfigError(f"{key}: {value!r} does not have {len(args)} items")
        for i, (item, item_hint) in enumerate(zip(value, args)):
            check_value(item, item_hint, f"{key}[{i}]")
    elif dataclasses.is_dataclass(hint) and not isinstance(value, hint):
        raise ConfigError(f"{key}: {value!r} is not a table of {hint.__name__} settings")


def check_config(config: Any, prefix: str = "") -> None:
    """Raise ConfigError naming the first field of ``config`` (a dataclass, its nested
    ones in turn) whose value has the wrong type or lies outside its declaration."""
    hints = typing.get_type_hints(type(config))
    for field in dataclasses.fields(config):
        key = f"{prefix}{field.name}"
        value = getattr(config, field.name)
        check_value(value, hints[field.name], key)
        if dataclasses.is_dataclass(value):
            check_config(value, f"{key}.")
        else:
            check_field(field, value, key)


def check_declared(config: Any, prefix: str = "") -> None:
    """ConfigError naming ``prefix + field`` for the first field of the dataclass
    ``config`` whose value is outside what its declaration allows: ``choices`` or the
    inclusive bounds ``low`` / ``high`` in the field's metadata
    (:func:`nova_data.config.settings.setting`; each item of a tuple; None values pass)."""
    for f in dataclasses.fields(config):
        check_field(f, getattr(config, f.name), f"{prefix}{f.name}")


def check_setting(cls: type, name: str, value: Any) -> None:
    """:func:`check_declared` for one value of the setting ``name`` of the dataclass
    ``cls`` (a value used without making the config: export's splits of a submission)."""
    check_field(next(f for f in dataclasses.fields(cls) if f.name == name), value, name)


def check_field(f: dataclasses.Field, value: Any, key: str) -> None:
    """ConfigError naming ``key`` when ``value`` is outside the choices or bounds the
    field ``f`` declares (None passes)."""
    if value is None:
        return
    choices, low, high = (f.metadata.get(k) for k in ("choices", "low", "high"))
    items = value if isinstance(value, tuple) else (value,)
    if choices is not None:
        for item in items:
            if item not in choices:
                raise ConfigError(f"{key}: {item!r} is not one of {list(choices)}")
    if low is None and high is None:
        return
    for item in items:
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            raise ConfigError(f"{key}: {item!r} is not a number")
        if (low is not None and item < low) or (high is not None and item > high):
            top = "inf" if high is None else high
            raise ConfigError(f"{key}: {item!r} is outside [{low}, {top}]")
