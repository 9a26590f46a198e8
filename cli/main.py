"""``nova-data``: the click command group.

Commands only parse arguments into config objects and call the library.
"""

from __future__ import annotations

import importlib

import click
from nova_data_cli.logging_setup import LOG_LEVELS, configure_logging

from nova_data.version import __version__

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


def main() -> None:
    """Console-script entry point."""
    cli(prog_name="nova-data")


if __name__ == "__main__":
    main()
