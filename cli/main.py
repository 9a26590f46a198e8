"""``nova-data``: the click command group.

Commands only parse arguments into config objects and call the library.
"""

from __future__ import annotations

import importlib
import logging

import click
from nova_data_cli.logging_setup import LOG_LEVELS, configure_logging

from nova_data.errors import (
    ConfigError,
    GeometryError,
    NovaDataError,
    SchemaError,
    ShardError,
    SourceError,
)
from nova_data.version import __version__

log = logging.getLogger("nova_data_cli")

# The exit code of each kind of error a command ends with (1: the command ran and found
# failures, e.g. failed scenes or validation problems; 2: a usage error). docs/reliability.md.
EXIT_CODES = (
    (ConfigError, 3),
    (SourceError, 4),
    (ShardError, 5),
    (SchemaError, 6),
    (GeometryError, 7),
    (NovaDataError, 3),
)
OS_ERROR_EXIT = 8  # the machine refused: a full disk, a permission, a missing file


def exit_code(exc: BaseException) -> int:
    """The exit code a command ends with for ``exc``."""
    if isinstance(exc, OSError):
        return OS_ERROR_EXIT
    return next(code for kind, code in EXIT_CODES if isinstance(exc, kind))


# Command name -> "module:attribute". A command's module is imported when it runs (or
# when --help lists the commands), so `build-shards` and the worker processes it spawns
# (which import the entry script again) do not import training, scoring and export.
COMMANDS = {
    "ablate": "nova_data_cli.ablate_cmd:ablate_cmd",
    "build-shards": "nova_data_cli.build_cmd:build_shards_cmd",
    "export": "nova_data_cli.export_cmd:export_cmd",
    "inspect": "nova_data_cli.build_cmd:inspect_cmd",
    "schema": "nova_data_cli.schema_cmd:schema",
    "score": "nova_data_cli.score_cmd:score_cmd",
    "synth": "nova_data_cli.synth_cmd:synth",
    "train": "nova_data_cli.train_cmd:train_cmd",
    "validate": "nova_data_cli.build_cmd:validate_cmd",
}


class _LazyGroup(click.Group):
    """A group whose commands are imported by name when asked for."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def invoke(self, ctx: click.Context):
        """Run the command; the project's errors (and the machine's OSErrors) end it with
        one ``Error:`` line naming the file, key or record and the code of their kind, the
        traceback logged at debug level only."""
        try:
            return super().invoke(ctx)
        except (NovaDataError, OSError) as exc:
            log.debug("the command ended with this error", exc_info=exc)
            message = str(exc) if not isinstance(exc, OSError) else _os_message(exc)
            click.echo(f"Error: {message}", err=True)
            ctx.exit(exit_code(exc))

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attribute = COMMANDS[name].split(":")
        return getattr(importlib.import_module(module), attribute)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="nova-data")
@click.option(
    "--log-level",
    type=click.Choice(LOG_LEVELS, case_sensitive=False),
    default="info",
    show_default=True,
    help="Verbosity of the library's log messages (stderr).",
)
def cli(log_level: str) -> None:
    """Turn driving logs (nuScenes, Waymo, the synthetic town) into token-ready records."""
    configure_logging(log_level.lower())


def _os_message(exc: OSError) -> str:
    """An OSError as one line: the file, then what the system said."""
    where = exc.filename if exc.filename is not None else ""
    what = exc.strerror or str(exc)
    return f"{where}: {what}" if where else what


def main() -> None:
    """Console-script entry point."""
    cli(prog_name="nova-data")


if __name__ == "__main__":
    main()
