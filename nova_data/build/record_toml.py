"""Record settings from a TOML file: ``build-shards --config FILE.toml``.

``[record]`` holds RecordConfig's own keys (image_size, jpeg_quality, goal_k, ...);
``[depth]``, ``[map]``, ``[goal]``, ``[motion]`` and ``[map_vectors]`` its sections' keys
(a ``[map_vectors]`` table turns the vector columns on unless it says ``enabled =
false``). Every key given replaces the default; an unknown table or key, or a value of
the wrong type or range (:mod:`nova_data.config.check`), is a ConfigError naming the
file and the key.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from nova_data.config.toml_tables import read_tables, table_values
from nova_data.errors import ConfigError
from nova_data.records import RecordConfig

__all__ = ["RECORD_SECTIONS", "record_config_from_toml"]

RECORD_SECTIONS = ("depth", "map", "goal", "motion", "map_vectors")


def record_config_from_toml(path: Path) -> RecordConfig:
    """[record] keys, and the RECORD_SECTIONS tables, over the defaults."""
    data = read_tables(path, ("record", *RECORD_SECTIONS), "record config")
    base = RecordConfig()
    top = table_values(path, "record", data.get("record", {}), RecordConfig)
    for name in RECORD_SECTIONS:
        if name not in data:
            continue
        current = getattr(base, name)
        values = table_values(path, name, data[name], type(current))
        if name == "map_vectors":
            values.setdefault("enabled", True)
        try:
            top[name] = replace(current, **values)
        except (ConfigError, TypeError, ValueError) as exc:
            raise ConfigError(f"{path}: [{name}]: {exc}") from None
    try:
        # RecordConfig checks every value's type and range (nova_data.config.check).
        return replace(base, **top)
    except (ConfigError, TypeError) as exc:  # TypeError: e.g. a section given as a key
        raise ConfigError(f"{path}: {exc}") from None
