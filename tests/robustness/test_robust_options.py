"""Options and configs are checked before any work, with the key named."""

from __future__ import annotations

import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli as main

from nova_data.errors import ConfigError
from nova_data.reading.dataset import ShardDataset, ShardIterableDataset


@pytest.mark.parametrize(
    "args, key",
    [
        (["build-shards", "--out", "x", "--max-error-rate", "nan"], "--max-error-rate"),
        (["build-shards", "--out", "x", "--max-shard-mb", "inf"], "--max-shard-mb"),
        (["build-shards", "--out", ""], "--out"),
        (["train", "--data", ".", "--out", "r", "--lr", "nan"], "--lr"),
    ],
)
def test_cli_refuses_non_finite_and_empty_values(args, key, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 2 and key in result.output
    assert list(tmp_path.iterdir()) == []  # nothing was started


@pytest.mark.parametrize(
    "toml, key",
    [
        ("[record]\njpeg_quality = 101\n", "record.jpeg_quality"),
        ("[record]\njpeg_quality = 90.5\n", "record.jpeg_quality"),
        ("[motion]\nv_max_mps = 0.0\n", "record.motion.v_max_mps"),
        ("[motion]\nv_max_mps = nan\n", "record.motion.v_max_mps"),
        ('[depth]\nwidth = "wide"\n', "record.depth.width"),
        ("[record]\nimage_size = [224]\n", "record.image_size"),
        ("[depth\n", "not a readable TOML record config"),
    ],
)
def test_toml_values_are_typed_and_ranged(toml, key, tmp_path):
    config = tmp_path / "c.toml"
    config.write_text(toml)
    result = CliRunner().invoke(
        main, ["build-shards", "--out", str(tmp_path / "o"), "--config", str(config)]
    )
    assert result.exit_code == 3 and key in result.output, result.output
    assert not (tmp_path / "o").exists()


def test_dataset_arguments_are_checked(dataset):
    with pytest.raises(ConfigError, match="rank 2 / world_size 2"):
        ShardIterableDataset(dataset, rank=2, world_size=2)
    with pytest.raises(ConfigError, match="no_such_column"):
        ShardDataset(dataset, columns=["speed_mps", "no_such_column"])
    ds = ShardDataset(dataset, transform=None)
    with pytest.raises(TypeError, match="not an integer"):
        ds[1.5]
