"""A training run's files survive a kill: the checkpoint is published whole and a resume
keeps exactly the metrics rows of the steps the checkpoint holds."""

from __future__ import annotations

import json

import pytest
import torch

from nova_data.drive.model import run_files
from nova_data.drive.model.run_files import open_metrics, save_checkpoint
from nova_data.errors import ConfigError


def test_a_save_killed_mid_write_leaves_the_last_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    save_checkpoint({"step": 1, "w": torch.ones(3)}, path)

    def dies_half_way(state, target):
        with open(target, "wb") as fh:
            fh.write(b"PK\x03\x04 half a zip")
        raise KeyboardInterrupt

    monkeypatch.setattr(run_files.torch, "save", dies_half_way)
    with pytest.raises(KeyboardInterrupt):
        save_checkpoint({"step": 2, "w": torch.zeros(3)}, path)
    monkeypatch.undo()
    state = torch.load(path, weights_only=True)
    assert state["step"] == 1 and torch.equal(state["w"], torch.ones(3))
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]
    # A .partial a killed process left behind does not stop the next save.
    (tmp_path / "checkpoint.pt.partial").write_bytes(b"stale")
    save_checkpoint({"step": 3}, path)
    assert torch.load(path, weights_only=True)["step"] == 3
    assert not (tmp_path / "checkpoint.pt.partial").exists()


def test_resume_drops_rows_past_the_checkpoint_and_a_cut_last_line(tmp_path):
    path = tmp_path / "metrics.jsonl"
    rows = [{"step": 1, "loss": 1.0}, {"step": 2, "loss": 0.9}, {"step": 2, "val_action": 0.5}]
    rows += [{"step": 3, "loss": 0.8}]  # written after the last checkpoint (step 2)
    path.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"step": 4, "lo')
    with open_metrics(path, resume_step=2) as fh:
        fh.write(json.dumps({"step": 3, "loss": 0.7}) + "\n")
        # Line-buffered: the row is on disk before the file is closed.
        on_disk = path.read_text().splitlines()
    assert [json.loads(line) for line in on_disk] == [*rows[:3], {"step": 3, "loss": 0.7}]


def test_a_new_run_starts_the_metrics_empty_and_a_bad_middle_line_is_an_error(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_text('{"step": 1}\nnot json\n{"step": 2}\n')
    with pytest.raises(ConfigError, match=r"metrics\.jsonl: line 2"):
        open_metrics(path, resume_step=5)
    assert path.read_text() == '{"step": 1}\nnot json\n{"step": 2}\n'  # left as it was
    with open_metrics(path, resume_step=None) as fh:
        assert fh.tell() == 0
    assert path.read_text() == ""


def test_a_packed_run_drives_as_the_run_and_starts_runs_but_does_not_resume(
    built_dataset, tmp_path
):
    """pack_run: the weights alone and the record config; the same predictions, scored
    without the shards, --init from it; --resume on it is refused with the reason."""
    import shutil

    from click.testing import CliRunner
    from nova_data_cli.main import cli

    from nova_data.drive.model.inference import Policy
    from nova_data.drive.model.run_files import pack_run
    from nova_data.drive.scoring.controllers import ModelDriver
    from nova_data.reading.dataset import ShardDataset

    shards = tmp_path / "shards"
    shutil.copytree(built_dataset, shards, ignore=shutil.ignore_patterns("_source"))
    run, packed = tmp_path / "run", tmp_path / "packed"
    train = ["train", "--data", str(shards), "--out", str(run), "--steps", "2"]
    result = CliRunner().invoke(cli, [*train, "--batch-size", "4"])
    assert result.exit_code == 0, result.output
    old_style = json.loads((run / "config.json").read_text())
    del old_style["record"]  # a run from before config.json held it: read from the manifest
    (run / "config.json").write_text(json.dumps(old_style))
    pack_run(run, packed)
    assert (packed / "checkpoint.pt").stat().st_size < (run / "checkpoint.pt").stat().st_size / 2
    assert json.loads((packed / "summary.json").read_text()) == json.loads(
        (run / "summary.json").read_text()
    )
    sample = ShardDataset(shards)[0]
    assert Policy.load(packed).predict(sample) == Policy.load(run).predict(sample)
    with pytest.raises(ConfigError, match="already exists"):
        pack_run(run, packed)
    shutil.rmtree(shards)
    assert ModelDriver.from_run(packed).cfg.image_size == (64, 64)
    with pytest.raises(ConfigError, match="manifest"):
        ModelDriver.from_run(run)
    resumed = ["train", "--data", str(built_dataset), "--out", str(packed), "--steps", "3"]
    result = CliRunner().invoke(cli, [*resumed, "--batch-size", "4", "--resume"])
    assert result.exit_code != 0 and "packed run" in result.output
    started = ["train", "--data", str(built_dataset), "--out", str(tmp_path / "next")]
    init = ["--steps", "1", "--batch-size", "4", "--init", str(packed / "checkpoint.pt")]
    result = CliRunner().invoke(cli, [*started, *init])
    assert result.exit_code == 0, result.output
