"""Paths in a manifest never lead outside the dataset root."""

from __future__ import annotations

import json
import shutil

import pytest

from nova_data.errors import ShardError
from nova_data.reading.check import validate_dataset
from nova_data.reading.dataset import ShardDataset, ShardIterableDataset
from nova_data.storage.confine import confined


@pytest.mark.parametrize(
    "rel", ["../outside/evil.parquet", "/etc/passwd", "train/../../x.parquet", "", "a\\b"]
)
def test_paths_outside_the_root_are_refused(rel, tmp_path):
    with pytest.raises(ShardError):
        confined(rel, tmp_path)


def test_a_symlink_out_of_the_root_is_refused(tmp_path):
    (tmp_path / "root").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "root" / "link").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ShardError, match="resolves outside"):
        confined("link/shard.parquet", tmp_path / "root")
    assert confined("train/./shard.parquet", tmp_path / "root") == "train/shard.parquet"


@pytest.mark.parametrize("how", ["dotdot", "absolute"])
def test_a_manifest_pointing_outside_is_refused_by_every_reader(dataset, tmp_path, how):
    path = dataset / "manifest.json"
    manifest = json.loads(path.read_text())
    shard = manifest["shards"][0]
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.copy(dataset / shard["path"], outside / "evil.parquet")  # the same bytes and hash
    shard["path"] = "../outside/evil.parquet" if how == "dotdot" else str(outside / "evil.parquet")
    path.write_text(json.dumps(manifest))
    assert any("outside the dataset root" in p for p in validate_dataset(dataset))
    for reader in (ShardDataset, ShardIterableDataset):
        with pytest.raises(ShardError, match="outside the dataset root"):
            reader(dataset, transform=None)
