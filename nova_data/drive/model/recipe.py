"""Training recipes: a run's settings as a TOML file, grouped by concern.

``nova-data train --recipe recipes/tiny320.toml --data ... --out ...`` reads one; options
given on the command line override it. Its sections are TrainConfig's
(``[run]``, ``[optim]``, ``[loss]``, ``[model]``, ``[init]``: train_config.py), its keys
their settings; ``init`` is a checkpoint path, relative to the working directory as on
the command line.

The data folders, the run folder and ``--resume`` are not part of a recipe: they say
where a run happens, not what it is. Every value is checked as its setting declares; an
unknown section or key, or a wrong type, is a ConfigError naming ``section.key``.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

from nova_data.config.check import check_value
from nova_data.config.toml_tables import read_tables, table_values
from nova_data.drive.model.train_config import SECTIONS, setting_fields
from nova_data.errors import ConfigError

__all__ = ["RECIPE_SECTIONS", "load_recipe", "recipe_of"]

# Section -> its settings, in the order of train_config.SECTIONS' fields.
RECIPE_SECTIONS: dict[str, tuple[str, ...]] = {
    name: tuple(f.name for f in dataclasses.fields(cls)) for name, cls in SECTIONS.items()
}


def _check(value: Any, hint: Any, key: str) -> Any:
    """``value`` as TrainConfig's ``hint`` wants it (a Path from a string), or ConfigError."""
    kinds = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
    if Path in kinds:
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{key}: {value!r} is not a path")
        if not Path(value).is_file():  # as the command line's --init checks
            raise ConfigError(f"{key}: {value} is not a file (paths are from the working folder)")
        return Path(value)
    check_value(value, hint, key)  # TOML has no null: a value given is never None
    return float(value) if float in kinds else value


def load_recipe(path: Path) -> dict[str, Any]:
    """Setting name -> value of the recipe at ``path`` (only the keys it sets), for
    ``TrainConfig.of``."""
    hints = {name: hint for name, (_, _, hint) in setting_fields().items()}

    def home(key: str) -> str:  # where a key put in the wrong section belongs
        section = next((s for s, keys in RECIPE_SECTIONS.items() if key in keys), None)
        return f" (it belongs in [{section}])" if section else ""

    out: dict[str, Any] = {}
    where = " (data, out and resume are given on the command line)"
    for section, table in read_tables(path, RECIPE_SECTIONS, "recipe", where).items():
        for key, value in table_values(path, section, table, SECTIONS[section], home).items():
            out[key] = _check(value, hints[key], f"{path}: {section}.{key}")
    return out


def recipe_of(settings: dict[str, Any]) -> str:
    """The TOML recipe of TrainConfig ``settings`` (a run's config.json ``train``), each
    section in RECIPE_SECTIONS' order; None values are left out (TOML has no null)."""
    lines = []
    for section, keys in RECIPE_SECTIONS.items():
        present = [k for k in keys if settings.get(k) is not None]
        if not present:
            continue
        lines.append(f"[{section}]")
        for key in present:
            value = settings[key]
            if isinstance(value, bool):
                text = "true" if value else "false"
            elif isinstance(value, int | float):
                text = repr(value)
            else:
                text = '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'
            lines.append(f"{key} = {text}")
        lines.append("")
    return "\n".join(lines)
