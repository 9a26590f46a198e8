"""``nova-data validate``: every shard against the manifest, every record against the contract."""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq

from nova_data.contract import load_contract, validate_table
from nova_data.contract.arrow import METADATA_VERSION_KEY
from nova_data.sinks.parquet import sha256_of

__all__ = ["validate_dataset"]


def validate_dataset(root: Path, *, records: bool = True) -> list[str]:
    """Every problem found, each naming the shard (empty = the dataset is sound)."""
    root = Path(root)
    path = root / "manifest.json"
    if not path.is_file():
        return [f"{path}: no manifest (the build did not finish)"]
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        return [f"{path}: not valid JSON ({exc.msg})"]
    contract = load_contract(manifest.get("schema_version", 1))
    problems: list[str] = []
    listed = set()
    for shard in manifest["shards"]:
        rel = shard["path"]
        listed.add(rel)
        file = root / rel
        if not file.is_file():
            problems.append(f"{rel}: shard listed in the manifest is missing")
            continue
        if file.stat().st_size != shard["bytes"]:
            problems.append(f"{rel}: {file.stat().st_size} bytes, manifest says {shard['bytes']}")
        if sha256_of(file) != shard["sha256"]:
            problems.append(f"{rel}: sha256 differs from the manifest (corrupted or replaced)")
            continue
        if shard.get("format") == "mcap":
            problems.extend(_check_mcap(file, rel, shard, contract, records))
            continue
        try:
            pf = pq.ParquetFile(file)
        except Exception as exc:  # pyarrow raises several types for a damaged file
            problems.append(f"{rel}: unreadable Parquet ({exc})")
            continue
        if (
            pf.metadata.num_rows != shard["rows"]
            or pf.metadata.num_row_groups != shard["row_groups"]
        ):
            problems.append(
                f"{rel}: {pf.metadata.num_rows} rows / {pf.metadata.num_row_groups} row groups, "
                f"manifest says {shard['rows']} / {shard['row_groups']}"
            )
        version = (pf.schema_arrow.metadata or {}).get(METADATA_VERSION_KEY, b"").decode()
        if version != str(manifest["schema_version"]):
            problems.append(
                f"{rel}: contract version {version!r}, manifest says {manifest['schema_version']}"
            )
        if records:
            problems.extend(f"{rel}: {p}" for p in validate_table(pf.read(), contract))
    for file in sorted([*root.glob("*/*.parquet"), *root.glob("*/*.mcap")]):
        rel = str(file.relative_to(root))
        if rel not in listed and not rel.startswith("_source"):
            problems.append(f"{rel}: shard on disk is not in the manifest")
    return problems


def _check_mcap(file: Path, rel: str, shard: dict, contract, records: bool) -> list[str]:
    from nova_data.sinks.mcap_sink import read_mcap_tables

    try:
        table = read_mcap_tables(file)
    except Exception as exc:  # the mcap reader raises several types for a damaged file
        return [f"{rel}: unreadable MCAP ({exc})"]
    problems = []
    if table.num_rows != shard["rows"]:
        problems.append(f"{rel}: {table.num_rows} records, manifest says {shard['rows']}")
    if records:
        problems.extend(f"{rel}: {p}" for p in validate_table(table, contract))
    return problems
