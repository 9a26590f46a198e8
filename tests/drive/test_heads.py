"""The auxiliary heads' registry (drive/model/heads.py) and the names that follow from it."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from nova_data.drive.model.config import ModelConfig
from nova_data.drive.model.heads import AUX_HEADS
from nova_data.drive.model.losses import LossWeights, total_loss
from nova_data.drive.model.novadrive import NovaDrive
from nova_data.drive.model.run_files import ADDABLE_PARTS
from nova_data.drive.model.train_config import LossSettings, TrainConfig


def test_every_head_has_its_model_flag_loss_weight_and_init_part():
    model_flags = {f.name for f in dataclasses.fields(ModelConfig)}
    loss_settings = {f.name: f for f in dataclasses.fields(LossSettings)}
    weights = {f.name: f for f in dataclasses.fields(LossWeights)}
    for name in AUX_HEADS:
        assert f"{name}_head" in model_flags
        assert loss_settings[f"{name}_loss"].default == 0.0  # off unless asked for
        assert weights[name].default == 0.0
        assert f"{name}_head." in ADDABLE_PARTS


def _batch(cfg: ModelConfig, b: int = 2) -> dict:
    g = torch.Generator().manual_seed(0)
    return {
        "image": torch.rand(b, 3, 224, 224, generator=g),
        "depth_tokens": torch.rand(b, cfg.depth_grid, cfg.depth_grid, generator=g),
        "depth_coverage": torch.rand(b, cfg.depth_grid, cfg.depth_grid, generator=g),
        "map": torch.rand(b, cfg.map_layers, 256, 256, generator=g),
        "goal_ids": torch.randint(1, cfg.goal_vocab, (b, cfg.goal_k), generator=g),
        "action": torch.rand(b, 2, generator=g),
        "occupancy": torch.zeros(b, 64, 64),
        "rationale_ids": torch.randint(0, cfg.rationale_vocab, (b, cfg.rationale_k), generator=g),
        "future": torch.rand(b, cfg.future_steps, 3, generator=g) * 10,
        "future_valid": torch.ones(b, cfg.future_steps, dtype=torch.bool),
        "light": torch.tensor([0, 3]),
    }


@pytest.mark.parametrize("light_from", ["act", "camera"])
def test_each_head_is_built_run_and_trained_by_its_entry(light_from):
    """With every head on, the model has each as <name>_head with weights <name>_head.*,
    outputs each under its key, and the total loss has a part per head that its weight
    scales; with every head off, none of that."""
    on = NovaDrive(ModelConfig(future_head=True, light_head=True, light_from=light_from)).eval()
    off = NovaDrive(ModelConfig()).eval()
    batch = _batch(on.cfg)
    with torch.no_grad():
        out_on, out_off = on(batch), off(batch)
    assert out_on["future"].shape == (2, on.cfg.future_steps, 2)
    assert out_on["light_logits"].shape == (2, 4)
    keys = {k.split(".")[0] for k in on.state_dict()}
    for head in AUX_HEADS.values():
        assert f"{head.name}_head" in keys and f"{head.name}_head" not in {
            k.split(".")[0] for k in off.state_dict()
        }
        assert head.output in out_on and head.output not in out_off
    kw = {"prev_out": None, "v_max_mps": 15.0, "wheelbase_m": 2.7}
    bare = LossWeights(smoothness=0.0, collision=0.0, rationale=0.0)
    _, parts = total_loss(out_on, batch, bare, **kw)
    assert set(parts) == {"action"}  # weights 0: no head's loss
    weighted = LossWeights(smoothness=0.0, collision=0.0, rationale=0.0, future=1.0, light=2.0)
    total, parts = total_loss(out_on, batch, weighted, **kw)
    assert set(parts) == {"action", "future", "light"}
    expected = parts["action"] + parts["future"] + 2.0 * parts["light"]
    assert float(total) == pytest.approx(expected, rel=1e-6)
    unlabelled = {k: v for k, v in batch.items() if k != "light"}
    with pytest.raises(KeyError, match=r"the light head's loss needs the batch's \['light'\]"):
        total_loss(out_on, unlabelled, weighted, **kw)
    # The light classes' weights reach the light loss.
    heavy = torch.tensor([1.0, 1.0, 1.0, 50.0])
    _, reweighted = total_loss(out_on, batch, weighted, **kw, head_inputs={"light": heavy})
    assert reweighted["light"] != pytest.approx(parts["light"])


def test_training_turns_on_the_heads_whose_loss_weight_is_above_zero(built_dataset):
    from nova_data.drive.model.train import TrainData, build_model_config
    from nova_data.reading.dataset import read_manifest

    data = TrainData(None, None, "", read_manifest(built_dataset), "waypoint", None, [], None)
    cases = [
        ({}, set()),
        ({"light_loss": 0.5}, {"light"}),
        ({"future_loss": 1.0, "light_loss": 0.1}, {"future", "light"}),
    ]
    for weights, heads in cases:
        mcfg = build_model_config(TrainConfig.of("d", "o", steps=1, **weights), data)
        assert {name for name in AUX_HEADS if getattr(mcfg, f"{name}_head")} == heads
