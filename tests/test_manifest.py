"""The typed manifest: a built manifest reads and writes back to the same JSON, older
manifests open with defaults, and wrong types are named by key."""

from __future__ import annotations

import json

import pytest

from nova_data.contract.manifest import MANIFEST_FORMAT, Manifest
from nova_data.errors import ShardError


def test_a_built_manifest_round_trips_exactly(built_dataset):
    raw = json.loads((built_dataset / "manifest.json").read_text())
    manifest = Manifest.from_json(raw)
    assert manifest.to_json() == raw
    assert manifest.format == MANIFEST_FORMAT and manifest.schema_version == 4
    assert manifest.shards[0].rows > 0 and len(manifest.shards[0].sha256) == 64
    assert manifest.future_step_s == 0.5 and manifest.goal_mode == "waypoint"
    assert manifest.normalisation.v_max_mps == raw["normalisation"]["v_max_mps"]
    assert {e.episode_id for e in manifest.episodes} == {e["episode_id"] for e in raw["episodes"]}


def test_an_early_manifest_opens_with_defaults():
    raw = {
        "schema_version": 1,
        "dims": {"goal_k": 8},
        "shards": [
            {"path": "train/shard-00000.parquet", "rows": 3, "bytes": 10, "sha256": "0" * 64}
        ],
    }
    m = Manifest.from_json(raw)
    assert m.shards[0].format == "parquet" and m.shards[0].split == ""
    assert m.normalisation is None and m.source.kind == "" and m.episodes == ()
    with pytest.raises(ShardError, match="no record config"):
        _ = m.goal_mode  # a reader that needs the record config says it is not there


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"shards": {}}, r"no 'shards' \(list\)"),
        ({"schema_version": "4"}, r"no 'schema_version' \(int\)"),
        ({"dims": {"goal_k": 8.5}}, "'dims' holds a value that is not an integer"),
        ({"shards": [3]}, "a shard entry is not an object"),
        ({"shards": [{"path": "a", "rows": "3", "bytes": 1, "sha256": "0" * 64}]}, "'rows' is str"),
        ({"shards": [{"path": "a", "rows": 3, "sha256": "0" * 64}]}, "no 'bytes'"),
        ({"normalisation": {"speed_mps": {"mean": 1}}}, "no 'std'"),
        ({"source": {"kind": 5}}, "'kind' is int, not str"),
    ],
)
def test_wrong_types_are_named_by_key(change, message):
    raw = {
        "schema_version": 4,
        "dims": {"goal_k": 8},
        "shards": [{"path": "a", "rows": 3, "bytes": 1, "sha256": "0" * 64}],
        **change,
    }
    with pytest.raises(ShardError, match=message):
        Manifest.from_json(raw, "d/manifest.json")
