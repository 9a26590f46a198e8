"""Damaged shards and checkpoints give a clear error naming the file."""

from __future__ import annotations

import json

import pytest
import torch

from nova_data.drive.model.run_files import read_checkpoint
from nova_data.errors import ConfigError, ShardError
from nova_data.reading.dataset import ShardDataset, ShardIterableDataset, collate


def _first_shard(dataset):
    manifest = json.loads((dataset / "manifest.json").read_text())
    return dataset / manifest["shards"][0]["path"]


@pytest.mark.parametrize("damage", ["truncate", "delete", "garbage"])
def test_a_damaged_shard_is_a_shard_error_naming_it(dataset, damage):
    shard = _first_shard(dataset)
    if damage == "truncate":
        shard.write_bytes(shard.read_bytes()[:-100])
    elif damage == "delete":
        shard.unlink()
    else:
        shard.write_bytes(b"garbage" * 100)
    with pytest.raises(ShardError, match=shard.name):
        ShardDataset(dataset, transform=None)


def test_a_damaged_shard_read_through_dataloader_workers_names_it(dataset):
    shard = _first_shard(dataset)
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    loader = torch.utils.data.DataLoader(
        ShardIterableDataset(dataset, shuffle=False),
        batch_size=2,
        num_workers=1,
        collate_fn=collate,
    )
    with pytest.raises(ShardError, match=shard.name):
        for _ in loader:
            pass


@pytest.mark.parametrize("content", [b"garbage", b"", "truncated", "wrong keys"])
def test_a_damaged_checkpoint_is_named(tmp_path, content):
    path = tmp_path / "checkpoint.pt"
    if content == "truncated":
        torch.save({"model": {"w": torch.zeros(1000)}, "step": 1}, path)
        path.write_bytes(path.read_bytes()[:-500])
    elif content == "wrong keys":
        torch.save({"weights": {}}, path)
    else:
        path.write_bytes(content)
    with pytest.raises(ConfigError, match="checkpoint"):
        read_checkpoint(path)
