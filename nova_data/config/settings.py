"""Settings declared once, on the frozen config dataclass that holds them.

:func:`setting` makes a dataclass field that carries, beside its default, what the rest of
the project needs to know about it: its help text, its allowed ``choices`` or inclusive
bounds ``low`` / ``high`` (checked by :func:`nova_data.config.check.check_declared` when
the config is made) and how a command offers it (:class:`CliForm`). From that one
declaration come the check, the command-line option (``cli/declared.py`` builds the
click options of ``build-shards``, ``train`` and ``synth`` from it) and, for training
settings, the recipe key. :func:`section` marks a nested config whose own settings are offered as
options of the same command (BuildConfig's ``engine``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import MISSING, dataclass
from typing import Any

from nova_data.errors import ConfigError

__all__ = [
    "FIELD_DEFAULT",
    "CliForm",
    "hashed_values",
    "like",
    "name_list",
    "section",
    "setting",
]


class _FieldDefault:
    """CliForm.default's marker: the option's default is the field's."""

    def __repr__(self) -> str:
        return "FIELD_DEFAULT"


FIELD_DEFAULT = _FieldDefault()


@dataclass(frozen=True)
class CliForm:
    """How a setting is offered on the command line.

    Attributes:
        flag: the option's name; None: ``--`` and the field's name, ``_`` written ``-``.
        default: the option's default where it is not the field's (a callable is called
            when the command is built, e.g. the CPU count); FIELD_DEFAULT: the field's.
        default_text: what ``--help`` shows as the default; None: the default itself
            (nothing for None).
        path: what a path option names: ``"dir"`` (an existing folder), ``"file"`` (an
            existing file) or ``"folder"`` (a folder, made when missing).
        parse: turns the option's value (a str, a Path or a tuple) into the field's; None:
            taken as it is. An option left at None is not passed (the field's default).
        hyphens: the choices are written with ``-`` for ``_`` on the command line.
        required: the command refuses to run without it.
        multiple: the option may be given several times (a tuple field, one item each).
    """

    flag: str | None = None
    default: Any = FIELD_DEFAULT
    default_text: str | None = None
    path: str | None = None
    parse: Callable[[Any], Any] | None = None
    hyphens: bool = False
    required: bool = False
    multiple: bool = False


def setting(
    default: Any = MISSING,
    help: str = "",
    *,
    default_factory: Callable[[], Any] | Any = MISSING,
    choices: tuple[str, ...] | None = None,
    low: float | None = None,
    high: float | None = None,
    cli: CliForm | None = CliForm(),  # frozen: one shared instance is safe
    hashed: bool | Callable[[Any], bool] = True,
) -> Any:
    """A config field: its ``default`` (or ``default_factory``), ``help`` text, allowed
    ``choices`` or inclusive bounds ``low`` / ``high`` (None: unbounded; a tuple's items
    are each checked), its command-line form (None: not an option) and whether it shapes
    the output (``hashed`` False: paths, workers, caches; left out of config hashes; a
    function of the value: hashed where it returns True, as an optional column family
    that leaves the hashes of builds without it as they were)."""
    metadata = {
        "help": help,
        "choices": choices,
        "low": low,
        "high": high,
        "cli": cli,
        "hashed": hashed,
    }
    if default_factory is not MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


_UNSET: Any = object()


def like(
    cls: type,
    name: str,
    *,
    help: str | None = None,
    choices: tuple[str, ...] | None = _UNSET,
    low: float | None = _UNSET,
    high: float | None = _UNSET,
    cli: CliForm | None = _UNSET,
) -> Any:
    """A field declared as the setting ``name`` of the config ``cls`` is (its default,
    help, choices and bounds), for a config that offers the same setting in another form:
    the town's scene length is ``synth --duration`` on TownConfig and ``build-shards
    --town-duration`` on the town source's options. ``help``, ``choices``, ``low``,
    ``high`` and ``cli`` replace the original's where given."""
    original = next(f for f in dataclasses.fields(cls) if f.name == name)
    meta = dict(original.metadata)
    if "cli" not in meta:
        raise TypeError(f"{cls.__name__}.{name} is not a declared setting")
    given = (("help", help), ("choices", choices), ("low", low), ("high", high), ("cli", cli))
    for key, value in given:
        if value is not _UNSET and not (key == "help" and value is None):
            meta[key] = value
    if original.default_factory is not MISSING:
        return dataclasses.field(default_factory=original.default_factory, metadata=meta)
    return dataclasses.field(default=original.default, metadata=meta)


def section(factory: Callable[[], Any], *, hashed: bool = True) -> Any:
    """A nested config field (made by ``factory`` by default) whose settings are offered
    as options of the command that offers its holder's (``hashed``: as :func:`setting`)."""
    return dataclasses.field(default_factory=factory, metadata={"section": True, "hashed": hashed})


def hashed_values(config: Any) -> dict[str, Any]:
    """The fields of the dataclass ``config`` that shape the output (every field not
    declared ``hashed=False``), nested dataclasses as dicts of theirs."""
    out = {}
    for f in dataclasses.fields(config):
        hashed = f.metadata.get("hashed", True)
        value = getattr(config, f.name)
        if not (hashed(value) if callable(hashed) else hashed):
            continue
        out[f.name] = hashed_values(value) if dataclasses.is_dataclass(value) else value
    return out


def name_list(text: str) -> tuple[str, ...]:
    """A CliForm ``parse`` for names separated by commas: each once, in the order given
    (``export --views``, ``ablate --variants``); ConfigError when there are none."""
    names = tuple(dict.fromkeys(v.strip() for v in text.split(",") if v.strip()))
    if not names:
        raise ConfigError(f"{text!r}: no names given")
    return names
