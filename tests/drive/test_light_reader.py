"""The camera-only light reader (model/light_reader.py) and training only what a run adds."""

from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data import ShardDataset
from nova_data.drive.model.config import LIGHT_CLASSES, ModelConfig
from nova_data.drive.model.inference import Policy
from nova_data.drive.model.light_reader import LightReader
from nova_data.drive.model.novadrive import NovaDrive


def test_the_reader_gives_four_logits_from_any_camera_size():
    reader = LightReader()
    for h, w in ((224, 224), (64, 64), (90, 160)):
        image = torch.randint(0, 256, (2, 3, h, w), dtype=torch.uint8)
        assert reader(image).shape == (2, len(LIGHT_CLASSES))


def test_a_camera_reader_sees_the_camera_and_nothing_else(town_shards):
    # The <act> head can take "standing" for "red"; the reader cannot see the ego history.
    torch.manual_seed(0)
    model = NovaDrive(ModelConfig(ego_history=True, light_head=True, light_from="camera")).eval()
    from nova_data.reading.dataset import collate

    batch = collate([ShardDataset(town_shards)[i] for i in range(2)])
    with torch.no_grad():
        seen = model(batch)["light_logits"]
        other = {**batch, "past_speed": batch["past_speed"] + 5.0, "map": batch["map"].flip(-1)}
        assert torch.equal(model(other)["light_logits"], seen)
        dark = {**batch, "image": batch["image"] // 4}
        assert not torch.equal(model(dark)["light_logits"], seen)


def _train(data, out, *extra) -> None:
    args = ["train", "--data", str(data), "--out", str(out), "--batch-size", "4"]
    result = CliRunner().invoke(cli, [*args, *extra])
    assert result.exit_code == 0, result.output


def test_a_reader_added_to_a_run_leaves_its_driving_as_it_was(town_shards, tmp_path):
    base, read = tmp_path / "base", tmp_path / "reader"
    _train(town_shards, base, "--steps", "2", "--ego-history")
    init = ["--init", str(base / "checkpoint.pt"), "--ego-history"]
    reader = ["--light-loss", "1", "--light-from", "camera", "--train-added-only"]
    _train(town_shards, read, "--steps", "3", "--lr", "1e-2", *init, *reader)
    before = torch.load(base / "checkpoint.pt", weights_only=True)["model"]
    after = torch.load(read / "checkpoint.pt", weights_only=True)["model"]
    added = sorted(set(after) - set(before))
    assert added and all(k.startswith("light_head.") for k in added)
    assert all(torch.equal(before[k], after[k]) for k in before)  # not one weight moved
    assert json.loads((read / "config.json").read_text())["model"]["light_from"] == "camera"
    sample = ShardDataset(town_shards)[0]
    (old,), (new,) = Policy.load(base).predict(sample), Policy.load(read).predict(sample)
    assert (new["steer_rad"], new["speed_mps"]) == (old["steer_rad"], old["speed_mps"])
    assert new["light"] in LIGHT_CLASSES


def test_a_reader_trained_alone_skips_the_policy_and_learns_the_same_weights(
    town_shards, tmp_path, monkeypatch
):
    """Its steps run the reader alone (train.READER_ONLY_STEPS): the weights are those the
    whole model's steps give, bit for bit, and do not depend on the frozen policy's; the
    final validation still runs the whole model."""
    from nova_data.drive.model import train

    base, other = tmp_path / "base", tmp_path / "other"
    _train(town_shards, base, "--steps", "2", "--ego-history", "--speed-target", "next")
    _train(town_shards, other, "--steps", "1", "--ego-history", "--speed-target", "next")
    reader = ["--light-loss", "1", "--light-from", "camera", "--train-added-only"]
    reader += ["--steps", "4", "--lr", "1e-2", "--ego-history", "--speed-target", "next"]

    def weights(run):
        state = torch.load(run / "checkpoint.pt", weights_only=True)["model"]
        return {k: v for k, v in state.items() if k.startswith("light_head.")}

    calls = []
    forward = NovaDrive.forward
    monkeypatch.setattr(NovaDrive, "forward", lambda self, b: calls.append(1) or forward(self, b))
    _train(town_shards, tmp_path / "fast", "--init", str(base / "checkpoint.pt"), *reader)
    fast_calls = len(calls)
    _train(town_shards, tmp_path / "fast2", "--init", str(other / "checkpoint.pt"), *reader)
    monkeypatch.setattr(train, "READER_ONLY_STEPS", False)
    calls.clear()
    _train(town_shards, tmp_path / "whole", "--init", str(base / "checkpoint.pt"), *reader)
    assert fast_calls < len(calls)  # the whole model's steps: two forwards each
    fast, whole = weights(tmp_path / "fast"), weights(tmp_path / "whole")
    assert fast and fast.keys() == whole.keys()
    assert all(torch.equal(fast[k], whole[k]) for k in fast)
    assert all(torch.equal(fast[k], v) for k, v in weights(tmp_path / "fast2").items())

    def validation(run):
        summary = json.loads((run / "summary.json").read_text())
        return {k: v for k, v in summary.items() if k.startswith("val_")}

    fast_val = validation(tmp_path / "fast")
    assert {"val_action_mse", "val_light_acc"} <= fast_val.keys()
    assert fast_val == validation(tmp_path / "whole")


def test_train_added_only_needs_an_init_run_and_something_added(town_shards, tmp_path):
    base = tmp_path / "base"
    _train(town_shards, base, "--steps", "1")
    args = ["train", "--data", str(town_shards), "--out", str(tmp_path / "r"), "--steps", "1"]
    result = CliRunner().invoke(cli, [*args, "--train-added-only"])
    assert result.exit_code != 0 and "needs init" in result.output
    result = CliRunner().invoke(
        cli, [*args, "--train-added-only", "--init", str(base / "checkpoint.pt")]
    )
    assert result.exit_code != 0 and "adds nothing" in result.output


@pytest.mark.parametrize("light_from", ["cam", ""])
def test_an_unknown_light_source_is_refused(light_from):
    from nova_data.errors import ConfigError

    with pytest.raises(ConfigError, match="light_from"):
        ModelConfig(light_head=True, light_from=light_from)
