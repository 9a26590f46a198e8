"""Record settings from a TOML file: ``build-shards --config FILE.toml``.

``[record]`` holds RecordConfig's own keys (image_size, jpeg_quality, goal_k, ...);
``[depth]``, ``[map]``, ``[goal]`` and ``[motion]`` its sections' keys. Every key given
replaces the default; an unknown table or key, or a value of the wrong type or range
(:mod:`nova_data.config_check`), is a ConfigError naming the file and the key.
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

from nova_data.errors import ConfigError
from nova_data.records import RecordConfig

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

__all__ = ["RECORD_SECTIONS", "record_config_from_toml"]

RECORD_SECTIONS = ("depth", "map", "goal", "motion")


def _tuples(table: dict) -> dict:
    """TOML arrays as the tuples RecordConfig's fields are."""
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items()}


def record_config_from_toml(path: Path) -> RecordConfig:
    """[record] keys, and [depth] / [map] / [goal] / [motion] tables, over the defaults."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    unknown = set(data) - {"record", *RECORD_SECTIONS}
    if unknown:
        raise ConfigError(f"{path}: unknown tables {sorted(unknown)}")
    base = RecordConfig()
    top = _tuples(data.get("record", {}))
    for name in RECORD_SECTIONS:
        if name not in data:
            continue
        if not isinstance(data[name], dict):
            raise ConfigError(f"{path}: {name} must be a table ([{name}])")
        current = getattr(base, name)
        known = {f.name for f in fields(current)}
        unknown = set(data[name]) - known
        if unknown:
            raise ConfigError(
                f"{path}: [{name}] has unknown keys {sorted(unknown)}; known {sorted(known)}"
            )
        try:
            top[name] = replace(current, **_tuples(data[name]))
        except (ConfigError, TypeError, ValueError) as exc:
            raise ConfigError(f"{path}: [{name}]: {exc}") from None
    try:
        # RecordConfig checks every value's type and range (nova_data.config_check).
        return replace(base, **top)
    except (ConfigError, TypeError) as exc:  # TypeError: e.g. a key given as a table
        raise ConfigError(f"{path}: {exc}") from None
