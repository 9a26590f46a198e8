"""Type and range checks of frozen config dataclasses, for values from TOML, JSON or code.

A config read from a file is checked before any work starts: every field has its
annotated type (``int`` not ``float`` or ``bool``; ``float`` finite, an ``int`` accepted),
tuples have their length and element types, nested configs are checked in turn, and the
ranges :data:`RANGES` states hold. Errors name the key: ``record.depth.width``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any

from nova_data.errors import ConfigError

__all__ = [
    "CHOICES",
    "RANGES",
    "check_config",
    "check_declared",
    "check_field",
    "check_setting",
    "check_value",
]

# (low, high) inclusive bounds per dotted key below the record config; None: unbounded.
RANGES: dict[str, tuple[float | None, float | None]] = {
    "jpeg_quality": (1, 100),
    "image_size": (1, 8192),
    "goal_k": (1, None),
    "rationale_k": (1, None),
    "depth.width": (1, 16384),
    "depth.height": (1, 16384),
    "depth.grid": (1, 1024),
    "depth.max_depth_m": (1e-3, None),
    "depth.completion_scale": (1, 64),
    "depth.coverage_gap_px": (0, None),
    "map.radius_m": (1e-3, None),
    "map.size_px": (1, 8192),
    "map.line_width_m": (0, None),
    "goal.spacing_m": (1e-3, None),
    "goal.lookahead_m": (0, None),
    "goal.command_horizon_s": (0, None),
    "goal.command_lateral_m": (0, None),
    "goal.turn_angle_deg": (1e-3, 180),
    "goal.turn_window_m": (1, None),
    "goal.intent_horizon_m": (0, None),
    "motion.smooth_s": (0, None),
    "motion.min_speed_mps": (0, None),
    "motion.v_max_mps": (1e-3, None),
    "motion.future_steps": (1, None),
    "motion.future_dt_s": (1e-3, None),
    "motion.past_steps": (1, None),
    "motion.past_dt_s": (1e-3, None),
}

# Allowed values of string settings, per dotted key below the record config.
CHOICES: dict[str, tuple[str, ...]] = {
    "depth.png_filter": ("up", "adaptive"),  # features.depth.PNG_FILTERS
    "goal.mode": ("waypoint", "command", "intent", "route_text"),  # features.goals.GOAL_MODES
}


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
    """Raise ConfigError naming the first field of ``config`` (a dataclass) that is wrong."""
    hints = typing.get_type_hints(type(config))
    for field in dataclasses.fields(config):
        key = f"{prefix}{field.name}"
        value = getattr(config, field.name)
        check_value(value, hints[field.name], key)
        if dataclasses.is_dataclass(value):
            check_config(value, f"{key}.")
            continue
        short = key.split(".", 1)[1] if key.startswith("record.") else key
        if short in CHOICES and value not in CHOICES[short]:
            raise ConfigError(f"{key}: {value!r} is not one of {list(CHOICES[short])}")
        bounds = RANGES.get(short)
        if bounds is None:
            continue
        low, high = bounds
        for item in value if isinstance(value, tuple) else (value,):
            if (low is not None and item < low) or (high is not None and item > high):
                top = "inf" if high is None else high
                raise ConfigError(f"{key}: {item!r} is outside [{low}, {top}]")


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
