"""``nova-data schema``: print the record contract."""

from __future__ import annotations

import json

import click

from nova_data.contract import SCHEMA_VERSION, arrow_schema, load_contract
from nova_data.contract.doc import render_markdown


@click.command()
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["markdown", "json", "arrow"]),
    default="markdown",
    show_default=True,
    help="markdown: the docs page; json: the contract data; arrow: the pyarrow schema.",
)
@click.option(
    "--version",
    "schema_version",
    type=int,
    default=SCHEMA_VERSION,
    show_default=True,
    help="Contract version (the one build-shards writes by default; earlier ones for old shards).",
)
def schema(fmt: str, schema_version: int) -> None:
    """Print the record contract (the columns every shard has)."""
    contract = load_contract(schema_version)
    if fmt == "markdown":
        click.echo(render_markdown(contract))
    elif fmt == "json":
        click.echo(json.dumps(contract.raw, indent=1, ensure_ascii=False))
    else:
        click.echo(
            arrow_schema(contract).to_string(show_field_metadata=False, show_schema_metadata=False)
        )
