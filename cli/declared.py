"""Click options made from declared settings (:mod:`nova_data.config.settings`).

A config dataclass's fields declare their default, help, choices or bounds and command-line
form once; :func:`declared_options` turns every field of such a config (and of its
:func:`~nova_data.config.settings.section` fields) into an option, and :func:`config_values`
turns the parsed options back into the config's keyword arguments. ``build-shards`` is
made this way from BuildConfig, ``ablate`` from AblationConfig, ``export``'s conversation
options from ExportConfig, ``synth``'s town options from TownConfig, ``train`` from the
training settings (option_for).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Iterator
from dataclasses import MISSING
from pathlib import Path
from typing import Any

import click
from nova_data_cli.params import FiniteFloat, FiniteFloatRange, NonEmptyPath, NonEmptyText

from nova_data.config.settings import FIELD_DEFAULT, CliForm

__all__ = [
    "SectionedCommand",
    "config_values",
    "declared_options",
    "declared_params",
    "option_for",
    "option_object",
    "setting_option",
]


class _SectionOption(click.Option):
    """An option that belongs to a section of its config (``[loss]`` for --light-loss)."""

    def __init__(self, *args: Any, section: str | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.section = section


class SectionedCommand(click.Command):
    """A command whose ``--help`` lists the options of each config section under its own
    heading (``[run] settings``, ...: ``section_title``), after the command's own options."""

    section_title = "[{}] settings"

    def format_options(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        groups: dict[str | None, list[tuple[str, str]]] = {None: []}
        for param in self.get_params(ctx):
            row = param.get_help_record(ctx)
            if row is not None:
                groups.setdefault(getattr(param, "section", None), []).append(row)
        for section, rows in groups.items():
            title = "Options" if section is None else self.section_title.format(section)
            with formatter.section(title):
                formatter.write_dl(rows)


_PATHS = {
    "dir": {"exists": True, "file_okay": False},
    "file": {"exists": True, "dir_okay": False},
    "folder": {"file_okay": False},
}


def _kind(hint: Any) -> Any:
    """The type a ``X | None`` hint holds (X), else the hint."""
    if typing.get_origin(hint) not in (typing.Union, types.UnionType):
        return hint
    return next(a for a in typing.get_args(hint) if a is not type(None))


def _scalar_type(kind: Any, meta: dict, form: CliForm):
    """The click type of one value of type ``kind`` with ``meta``'s choices or bounds."""
    low, high = meta.get("low"), meta.get("high")
    if meta.get("choices") is not None:
        choices = meta["choices"]
        return click.Choice([c.replace("_", "-") for c in choices] if form.hyphens else choices)
    if form.path is not None:
        return NonEmptyPath(path_type=Path, **_PATHS[form.path])
    if kind is int:
        return click.INT if low is None and high is None else click.IntRange(min=low, max=high)
    if kind is float:
        return FiniteFloat if low is None and high is None else FiniteFloatRange(low, high)
    return NonEmptyText


def option_for(
    dest: str, field: dataclasses.Field, hint: Any, section: str | None = None
) -> Callable:
    """The click option (a decorator) of the setting ``field`` (type ``hint``), whose value
    the command receives as ``dest``; ``section``: the config section it is listed under
    in the help of a :class:`SectionedCommand`."""
    decls, kwargs = _option_args(dest, field, hint, section)
    return click.option(*decls, cls=_SectionOption, **kwargs)


def option_object(
    dest: str, field: dataclasses.Field, hint: Any, section: str | None = None
) -> click.Option:
    """:func:`option_for` as the option itself, for a command that adds it at parse time."""
    decls, kwargs = _option_args(dest, field, hint, section)
    return _SectionOption(list(decls), **kwargs)


def _option_args(
    dest: str, field: dataclasses.Field, hint: Any, section: str | None
) -> tuple[tuple[str, str], dict[str, Any]]:
    """The parameter declarations and keyword arguments of a setting's click option."""
    meta = field.metadata
    form: CliForm = meta["cli"]
    flag = form.flag or "--" + field.name.replace("_", "-")
    default = form.default
    if default is FIELD_DEFAULT:
        default = None if field.default is MISSING else field.default
    elif callable(default):
        default = default()
    if form.hyphens and isinstance(default, str):
        default = default.replace("_", "-")
    kind = _kind(hint)
    common = {"section": section, "default": default, "help": meta["help"] or None}
    if kind is bool:  # --name, or --name/--no-name
        pair = {"show_default": True} if "/" in flag else {"is_flag": True}
        return (flag, dest), {**common, **pair}
    nargs, kind_type = 1, None
    if form.multiple:  # a tuple, one item each time the option is given
        kind = typing.get_args(kind)[0]
        common["multiple"] = True
    elif typing.get_origin(kind) is tuple and form.parse is None:
        items = typing.get_args(kind)
        nargs, kind = len(items), items[0]
    elif typing.get_origin(kind) is tuple:  # one text its parse splits; the config checks it
        kind_type = NonEmptyText
    shown = form.default_text or (default is not None and default != ())
    return (flag, dest), {
        **common,
        "type": kind_type or _scalar_type(kind, meta, form),
        "nargs": nargs,
        "required": form.required,
        "show_default": shown,
    }


def setting_option(cls: type, name: str) -> Callable:
    """The option of the setting ``name`` of the config ``cls`` alone (for a command that
    shares one setting of another's config: score's --template is export's)."""
    field = next(f for f in dataclasses.fields(cls) if f.name == name)
    return option_for(_dest((name,), field), field, typing.get_type_hints(cls)[name])


def _declared(
    cls: type, inside: str | None = None
) -> Iterator[tuple[tuple[str, ...], dataclasses.Field, Any]]:
    """(path of field names, field, hint) of every command-line setting of ``cls`` and of
    its sections (one level: a section holds no section), in declaration order."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.metadata.get("section"):
            if inside is not None:
                raise TypeError(f"{inside}.{f.name}: a section inside a section")
            for path, inner, hint in _declared(hints[f.name], f.name):
                yield (f.name, *path), inner, hint
        elif f.metadata.get("cli") is not None:
            yield (f.name,), f, hints[f.name]


def _dest(path: tuple[str, ...], field: dataclasses.Field) -> str:
    """The name a command receives a setting's value as: its flag's (the first of an
    ``--on/--off`` pair), without the dashes."""
    form: CliForm = field.metadata["cli"]
    return form.flag.split("/")[0][2:].replace("-", "_") if form.flag else path[-1]


def declared_options(cls: type) -> Callable:
    """A decorator adding one option per command-line setting of the config ``cls``."""
    declared = _unique(cls)

    def add(command: Callable) -> Callable:
        for (_, f, hint), dest in reversed(declared):
            command = option_for(dest, f, hint)(command)
        return command

    return add


def declared_params(cls: type, section: str | None = None) -> list[click.Option]:
    """The options of every command-line setting of the config ``cls``, as objects
    (listed under ``section`` in a :class:`SectionedCommand`'s help)."""
    return [option_object(dest, f, hint, section) for (_, f, hint), dest in _unique(cls)]


def _unique(cls: type) -> list[tuple[tuple[tuple[str, ...], dataclasses.Field, Any], str]]:
    """(declared setting, dest) of ``cls``; TypeError when two share an option name."""
    declared = list(_declared(cls))
    dests = [_dest(path, f) for path, f, _ in declared]
    if len(set(dests)) != len(dests):
        raise TypeError(f"{cls.__name__}: two settings share an option name ({dests})")
    return list(zip(declared, dests))


def _value(field: dataclasses.Field, value: Any) -> Any:
    """A parsed option's value as the field holds it."""
    form: CliForm = field.metadata["cli"]
    if form.hyphens:
        value = value.replace("-", "_")
    if form.parse is not None:
        return form.parse(value)
    return tuple(value) if isinstance(value, list) else value


def config_values(cls: type, options: dict[str, Any]) -> dict[str, Any]:
    """Keyword arguments for ``cls(...)`` from the command's ``options`` (by dest), each
    section's made in turn; an option left at None is not passed (the field's default)."""
    values: dict[str, Any] = {}
    sections: dict[str, dict[str, Any]] = {}
    for path, f, _ in _declared(cls):
        value = options[_dest(path, f)]
        if value is None:
            continue
        value = _value(f, value)
        if len(path) == 1:
            values[path[0]] = value
        else:  # one level of sections (BuildConfig.engine)
            sections.setdefault(path[0], {})[path[1]] = value
    hints = typing.get_type_hints(cls)
    for name, inner in sections.items():
        values[name] = hints[name](**inner)
    return values
