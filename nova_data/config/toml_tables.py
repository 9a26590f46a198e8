"""Config files in TOML: one table per section of a config dataclass.

The one reader behind ``build-shards --config`` (record_toml.py: ``[record]``,
``[depth]``, ...) and ``train --recipe`` (drive/model/recipe.py: ``[run]``, ``[optim]``,
...). :func:`read_tables` reads the file and refuses what is not a table of a known
section; :func:`table_values` refuses a key that is not a field of the section's
dataclass and gives arrays as the tuples the dataclasses hold. Each loader then checks
the values' types and ranges as its config declares them (``config_check``), so every
error names the file and ``section.key``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from nova_data.errors import ConfigError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

__all__ = ["read_tables", "table_values"]


def read_tables(
    path: Path, sections: Iterable[str], what: str, note: str = ""
) -> dict[str, dict[str, Any]]:
    """Section name -> its table, for the TOML file at ``path`` (a ``what``: "record
    config", "recipe"); ConfigError naming the file when it cannot be read or parsed,
    when a top-level key is not a table, or when a table is not one of ``sections``
    (followed by ``note``: what such a file does not hold)."""
    try:
        data = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: not a readable TOML {what} ({exc})") from None
    known = list(sections)
    for name, table in data.items():
        if name not in known:
            raise ConfigError(f"{path}: unknown section [{name}]; a {what} has {known}{note}")
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: {name} is not a [section]")
    return data


def table_values(
    path: Path,
    section: str,
    table: dict[str, Any],
    cls: type,
    hint: Callable[[str], str] = lambda key: "",
) -> dict[str, Any]:
    """``table``'s keys as values of the dataclass ``cls``'s fields (arrays as tuples);
    ConfigError naming ``section.key`` for a key that is none of them, followed by
    ``hint(key)`` (where the key belongs instead)."""
    fields = [f.name for f in dataclasses.fields(cls)]
    for key in table:
        if key not in fields:
            raise ConfigError(
                f"{path}: {section}.{key} is not a setting of [{section}]{hint(key)}; "
                f"it has {fields}"
            )
    return {k: (tuple(v) if isinstance(v, list) else v) for k, v in table.items()}
