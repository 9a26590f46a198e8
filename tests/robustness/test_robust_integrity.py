"""Resume and shard reuse trust only bytes whose sha256 matches; readers check it too."""

from __future__ import annotations

import hashlib
import json

import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.errors import ShardError
from nova_data.reading.check import validate_dataset
from nova_data.reading.dataset import ShardDataset


def _flip(path, at=-200):
    data = bytearray(path.read_bytes())
    data[at] ^= 0x20
    path.write_bytes(bytes(data))


def _rebuild(dataset, nuscenes_root3, record):
    return build_shards(
        BuildConfig(out=dataset, source="nuscenes", root=nuscenes_root3, record=record)
    )


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_flipped_part_is_converted_again_not_repacked(
    dataset, nuscenes_root3, small_record_config
):
    manifest = json.loads((dataset / "manifest.json").read_text())
    want = {s["path"]: s["sha256"] for s in manifest["shards"]}
    part = sorted((dataset / ".state" / "parts").glob("*.part"))[0]
    _flip(part)
    result = _rebuild(dataset, nuscenes_root3, small_record_config)
    assert result.skipped_done == 2  # the damaged scene was converted again
    again = json.loads((dataset / "manifest.json").read_text())
    assert {s["path"]: s["sha256"] for s in again["shards"]} == want
    assert validate_dataset(dataset) == []


def test_a_same_size_shard_flip_is_repaired_by_a_rerun(
    dataset, nuscenes_root3, small_record_config
):
    manifest = json.loads((dataset / "manifest.json").read_text())
    shard = dataset / manifest["shards"][0]["path"]
    good = _sha(shard)
    _flip(shard)
    assert any("sha256" in p for p in validate_dataset(dataset))
    _rebuild(dataset, nuscenes_root3, small_record_config)
    assert _sha(shard) == good and validate_dataset(dataset) == []


def test_shard_dataset_refuses_a_damaged_shard_naming_it(dataset):
    manifest = json.loads((dataset / "manifest.json").read_text())
    shard = dataset / manifest["shards"][0]["path"]
    _flip(shard, at=shard.stat().st_size // 2)  # inside a data page
    ds = ShardDataset(dataset, transform=None)
    with pytest.raises(ShardError, match=rf"{shard.name}.*sha256"):
        for i in range(len(ds)):
            ds[i]
    # Trusted storage: the check can be switched off (the page checksums still apply).
    trusting = ShardDataset(dataset, transform=None, verify=False)
    with pytest.raises(ShardError, match=shard.name):
        for i in range(len(trusting)):
            trusting[i]


def test_validate_fails_on_a_dataset_without_records_or_shards(dataset):
    path = dataset / "manifest.json"
    manifest = json.loads(path.read_text())
    path.write_text(json.dumps({k: v for k, v in manifest.items() if k != "shards"}))
    (problem,) = validate_dataset(dataset)
    assert "no list of shards" in problem
    path.write_text(json.dumps({**manifest, "shards": []}))
    assert any("holds no records" in p for p in validate_dataset(dataset))
