"""The reference model: shapes per preset, freezing, ablations, losses, checkpoints, training."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data import ShardDataset, collate
from nova_data.drive.model.config import ABLATIONS, PRESETS, apply_ablation
from nova_data.drive.model.inference import Policy
from nova_data.drive.model.losses import smoothness_loss
from nova_data.drive.model.novadrive import NovaDrive
from nova_data.drive.model.safety import collision_penalty, safety_check
from nova_data.errors import ConfigError


def _batch(b: int = 2, image: int = 64, grid: int = 256, k: int = 8) -> dict:
    g = torch.Generator().manual_seed(0)
    return {
        "image": torch.randint(0, 255, (b, 3, image, image), dtype=torch.uint8, generator=g),
        "depth_tokens": torch.rand(b, 16, 16, generator=g) * 40,
        "depth_coverage": torch.rand(b, 16, 16, generator=g),
        "map": torch.rand(b, 8, grid, grid, generator=g) > 0.5,
        "occupancy": torch.zeros(b, 2, grid, grid, dtype=torch.bool),
        "goal_ids": torch.randint(1, 800, (b, k), generator=g),
        "action": torch.zeros(b, 2),
        "rationale_ids": torch.randint(0, 100, (b, 16), generator=g),
    }


def test_tiny_shapes_and_small_paper_on_the_meta_device():
    out = NovaDrive(PRESETS["tiny"])(_batch())
    assert out["action"].shape == (2, 2) and out["rationale_logits"].shape == (2, 16, 122)
    for name in ("small", "paper"):
        with torch.device("meta"):
            model = NovaDrive(PRESETS[name])
            batch = {k: v.to("meta") for k, v in _batch(image=224).items()}
            out = model(batch)
        assert out["action"].shape == (2, 2), name
    with torch.device("meta"):
        paper = NovaDrive(PRESETS["paper"])
    trainable = [
        i for i, layer in enumerate(paper.backbone) if next(layer.parameters()).requires_grad
    ]
    assert trainable == list(range(25, 40))  # the top 15 of 40


def test_frozen_lower_layers_get_no_gradient():
    model = NovaDrive(replace(PRESETS["tiny"], backbone_layers=3, trainable_top=1))
    model(_batch())["action"].sum().backward()
    assert all(p.grad is None for layer in model.backbone[:2] for p in layer.parameters())
    assert all(p.grad is not None for p in model.backbone[2].parameters())
    frozen = NovaDrive(apply_ablation(PRESETS["tiny"], "frozen-backbone"))
    frozen(_batch())["action"].sum().backward()
    assert all(p.grad is None for p in frozen.backbone.parameters())


def test_no_goal_tokens_ignores_the_goal_and_no_map_ignores_the_map():
    torch.manual_seed(0)
    model = NovaDrive(apply_ablation(PRESETS["tiny"], "no-goal-tokens")).eval()
    a, b = _batch(), _batch()
    b["goal_ids"] = torch.randint(1, 800, (2, 8))
    assert torch.equal(model(a)["action"], model(b)["action"])
    full = NovaDrive(PRESETS["tiny"]).eval()
    assert not torch.equal(full(a)["action"], full(b)["action"])
    nomap = NovaDrive(apply_ablation(PRESETS["tiny"], "no-map-tokens")).eval()
    c = _batch()
    c["map"] = ~c["map"]
    assert torch.equal(nomap(a)["action"], nomap(c)["action"])
    for name in ABLATIONS:
        apply_ablation(PRESETS["tiny"], name)  # every name is known


def test_smoothness_and_collision_losses_have_the_right_sign():
    a = torch.tensor([[0.1, 0.5], [0.0, 0.3]])
    assert smoothness_loss(a, a) == 0 and smoothness_loss(a, a + 0.1) > 0
    occ = torch.zeros(2, 2, 256, 256, dtype=torch.bool)
    occ[:, 0, 81:96, 120:136] = True  # a car 6-9 m ahead of the ego
    fast = torch.tensor([[0.0, 0.4], [0.0, 0.4]], requires_grad=True)
    stop = torch.tensor([[0.0, 0.0], [0.0, 0.0]])
    assert (
        collision_penalty(fast, occ, 15.0, 2.588).mean()
        > collision_penalty(stop, occ, 15.0, 2.588).mean()
    )
    collision_penalty(fast, occ, 15.0, 2.588).mean().backward()
    assert fast.grad[:, 1].abs().sum() > 0  # it pushes the speed
    road = torch.ones(2, 256, 256, dtype=torch.bool)
    assert (
        safety_check(fast, occ, road, 15.0, 2.588).all()
        and not safety_check(stop, occ, road, 15.0, 2.588).any()
    )


def test_train_resume_checkpoint_and_inference(built_dataset, tmp_path):
    out = tmp_path / "run"
    args = [
        "train",
        "--data",
        str(built_dataset),
        "--out",
        str(out),
        "--steps",
        "3",
        "--batch-size",
        "4",
        "--val-every",
        "2",
    ]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "constant baseline" in result.output
    state = torch.load(out / "checkpoint.pt", weights_only=True)
    assert state["step"] == 3
    summary = json.loads((out / "summary.json").read_text())
    assert (
        summary["constant_baseline_val_action_mse"] >= 0 and (out / "loss.png").stat().st_size > 0
    )
    # The raw action MSE (not the standardised loss) is what the summary compares, per
    # dimension too; the constant's is the same mean over both dimensions.
    assert summary["model_val_action_mse"] == pytest.approx(
        (summary["val_steer_mse"] + summary["val_speed_norm_mse"]) / 2
    )
    assert summary["constant_baseline_val_action_mse"] == pytest.approx(
        (summary["val_baseline_steer_mse"] + summary["val_baseline_speed_norm_mse"]) / 2
    )
    assert len(summary["action_scale"]) == 2 and min(summary["action_scale"]) > 0
    # A kill after the metrics row of step 4 but before its checkpoint, mid-way through
    # the next row: the resume trains step 4 again and keeps one row per step.
    with open(out / "metrics.jsonl", "a") as fh:
        fh.write(json.dumps({"step": 4, "loss": 1.0}) + '\n{"step": 5, "lo')
    again = CliRunner().invoke(cli, [*args[:5], "--steps", "5", "--batch-size", "4", "--resume"])
    assert again.exit_code == 0, again.output
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows if "loss" in r] == [1, 2, 3, 4, 5]
    policy = Policy.load(out)
    ds = ShardDataset(built_dataset)
    preds = policy.predict([ds[0], ds[1]])
    assert len(preds) == 2 and {"steer_rad", "speed_mps", "rationale", "unsafe"} <= set(preds[0])
    assert policy.predict(ds[0])[0]["speed_mps"] >= 0
    assert collate([ds[0]])["image"].shape[0] == 1


def test_training_is_deterministic_on_cpu(built_dataset, tmp_path):
    from nova_data.drive.model.train import TrainConfig, train

    a = train(TrainConfig.of(data=built_dataset, out=tmp_path / "a", steps=2, batch_size=4))
    b = train(TrainConfig.of(data=built_dataset, out=tmp_path / "b", steps=2, batch_size=4))
    assert a["val_action"] == b["val_action"]
    sa = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)["model"]
    sb = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["model"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.parametrize(
    "ablation", ["data-fraction-0.25", "no-smoothness", "coarse-map", "concat-fusion"]
)
def test_ablations_train(built_dataset, tmp_path, ablation):
    from nova_data.drive.model.train import TrainConfig, train

    summary = train(
        TrainConfig.of(
            data=built_dataset, out=tmp_path / ablation, steps=1, batch_size=4, ablation=ablation
        )
    )
    assert summary["steps"] == 1


def test_action_loss_is_standardised_per_dimension():
    from nova_data.drive.model.losses import LossWeights, total_loss

    target = torch.tensor([[0.05, 0.5], [-0.05, 0.5]])
    out = {"action": torch.tensor([[0.0, 0.5], [0.0, 0.5]])}  # steering ignored, speed exact
    weights = LossWeights(smoothness=0.0, collision=0.0, rationale=0.0)
    kw = {"prev_out": None, "v_max_mps": 15.0, "wheelbase_m": 2.588}
    batch = {"action": target}
    _, raw = total_loss(out, batch, weights, **kw)
    _, scaled = total_loss(out, batch, weights, action_scale=torch.tensor([0.05, 0.2]), **kw)
    # (0.05^2 + 0) / 2 raw; standardised, a steering miss of one std costs 1 / 2.
    assert raw["action"] == pytest.approx(0.00125) and scaled["action"] == pytest.approx(0.5)


def test_goal_value_code_makes_neighbouring_bins_alike():
    from nova_data.drive.model.encoders import GoalEmbedding, goal_value_code
    from nova_data.features.goals import GoalTokenizer

    tok = GoalTokenizer()
    code = goal_value_code(tok.vocab_size, 4)
    assert code.shape == (tok.vocab_size, 12) and not code[:4].any()  # specials carry nothing
    assert goal_value_code(tok.vocab_size + 1, 4) is None  # a custom tokenizer: no code
    yaw = {round(v): tok._bin("yaw", v) for v in (-30, 10, 11)}
    assert torch.allclose(code[yaw[10], 4], torch.sin(torch.tensor(torch.pi * 10 / 180)))
    embed = GoalEmbedding(PRESETS["tiny"])
    e = embed(torch.tensor([[yaw[10], yaw[11], yaw[-30], 0, 0, 0, 0, 0]]))[0]
    assert (e[0] - e[1]).norm() < 0.5 * (e[0] - e[2]).norm()


def test_a_run_from_before_the_goal_value_code_still_loads(tmp_path):
    cfg = replace(PRESETS["tiny"], goal_value_code=False)
    model = NovaDrive(cfg)
    raw = json.loads(json.dumps(cfg.__dict__, default=list))
    del raw["goal_value_code"]  # config.json written by an older nova-data
    (tmp_path / "config.json").write_text(json.dumps({"model": raw}))
    torch.save({"model": model.state_dict()}, tmp_path / "checkpoint.pt")
    policy = Policy.load(tmp_path)
    assert policy.model.goal.value is None
    assert len(policy.predict(_batch(1))) == 1


def test_area_shrinking_keeps_thin_map_lines_and_small_lights():
    from nova_data.drive.model.encoders import shrink_image, shrink_map

    bits = torch.zeros(1, 1, 256, 256)
    bits[0, 0, 129:131] = 1.0  # a 0.4 m line across the tile, 2 px at 0.195 m/px
    bits[0, 0, :, 0:64] = 1.0  # an area layer covering the left quarter
    area, nearest = shrink_map(bits, 64, area=True), shrink_map(bits, 64, area=False)
    assert area.shape == (1, 1, 64, 64)
    assert torch.allclose(area[0, 0, 32, 16:], torch.full((48,), 0.5))  # in every block
    assert nearest[0, 0, 32:33, 16:].sum() == 0 and nearest[0, 0, :, 16:].sum() == 0  # missed
    assert torch.equal(area[0, 0, :, :16], torch.ones(64, 16))  # areas keep their extent
    assert torch.equal(shrink_map(bits, 256, area=True), bits)
    image = torch.zeros(1, 3, 224, 224)
    image[0, 0, 101:104, 150:153] = 1.0  # a 3x3 px red light
    small = shrink_image(image, 64, area=True)
    assert small[0, 0].max() > 0.3 and small[0, 0].sum() == pytest.approx(9 / 3.5**2, rel=0.05)
    assert small[0, 1:].abs().max() == 0


def test_a_run_from_before_area_shrinking_loads_with_point_sampling(tmp_path):
    cfg = replace(PRESETS["tiny"], area_resample=False)
    raw = json.loads(json.dumps(cfg.__dict__, default=list))
    del raw["area_resample"]  # config.json written by an older nova-data
    (tmp_path / "config.json").write_text(json.dumps({"model": raw}))
    torch.save({"model": NovaDrive(cfg).state_dict()}, tmp_path / "checkpoint.pt")
    policy = Policy.load(tmp_path)
    assert not policy.model.map.area and not policy.model.vision.antialias
    assert PRESETS["tiny"].area_resample  # new runs shrink by area


def test_steer_balance_weights_rare_sharp_frames_up_and_keeps_the_mean():
    import numpy as np

    from nova_data.drive.model.balance import SteerBalance
    from nova_data.drive.model.losses import LossWeights, total_loss

    steer = np.array([0.0] * 90 + [0.2] * 10)  # 90 % straight, 10 % sharp
    flat = SteerBalance(steer, 0.0)
    half, full = SteerBalance(steer, 0.5), SteerBalance(steer, 1.0)
    s = torch.tensor(steer, dtype=torch.float32)
    assert torch.allclose(flat(s), torch.ones(100))
    for bal in (half, full):
        assert bal(s).mean() == pytest.approx(1.0, rel=1e-5)  # the loss keeps its size
    ratio = lambda bal: float(bal(torch.tensor([0.2]))[0] / bal(torch.tensor([0.0]))[0])  # noqa: E731
    assert ratio(half) == pytest.approx(3.0, rel=1e-4) and ratio(full) == pytest.approx(9.0)
    assert float(full(torch.tensor([-0.2]))[0]) == float(full(torch.tensor([0.2]))[0])
    assert float(full(torch.tensor([5.0]))[0]) > 0  # beyond the top bin: the open last bin
    with pytest.raises(ValueError):
        SteerBalance(steer, -1.0)
    # In the loss: a miss on the sharp frame costs 9x a miss on the straight one.
    weights = LossWeights(smoothness=0.0, collision=0.0, rationale=0.0)
    kw = {"prev_out": None, "v_max_mps": 15.0, "wheelbase_m": 2.588}
    target = torch.tensor([[0.0, 0.0], [0.2, 0.0]])
    w = full(target[:, 0])
    miss_sharp = {"action": torch.tensor([[0.0, 0.0], [0.1, 0.0]])}
    miss_straight = {"action": torch.tensor([[0.1, 0.0], [0.2, 0.0]])}
    _, a = total_loss(miss_sharp, {"action": target}, weights, sample_weight=w, **kw)
    _, b = total_loss(miss_straight, {"action": target}, weights, sample_weight=w, **kw)
    assert a["action"] == pytest.approx(9.0 * b["action"], rel=1e-4)


def test_start_balance_weighs_pulling_away_up_to_waiting_at_each_stop_length():
    import numpy as np

    from nova_data.drive.model.balance import START_MPS, StartBalance, stopped_steps

    def past(stopped: int) -> list[float]:  # stood still for the last `stopped` steps
        return [0.0] * stopped + [5.0] * (10 - stopped)

    # 20 frames driving; 10 stopped for 6 steps (3 s), 2 of which pull away; 4 stopped for
    # 10 steps, all waiting; 2 stopped for only 2 steps (the token does not show it yet).
    speeds = np.array([past(0)] * 20 + [past(6)] * 10 + [past(10)] * 4 + [past(2)] * 2)
    target = np.array([8.0] * 20 + [1.0, 1.0] + [0.0] * 8 + [0.0] * 4 + [1.0, 0.0])
    ps, tg = torch.tensor(speeds, dtype=torch.float32), torch.tensor(target)
    assert stopped_steps(ps, 3).tolist() == [0] * 20 + [6] * 10 + [10] * 4 + [0, 0]
    assert stopped_steps(ps).tolist()[-2:] == [2, 2]
    full, half = (
        StartBalance(speeds, target, 1.0, min_stop_steps=3),
        StartBalance(speeds, target, 0.5, min_stop_steps=3),
    )
    for bal in (full, half):
        assert bal(ps, tg).mean() == pytest.approx(1.0, rel=1e-5)  # the loss keeps its size
    w = full(ps, tg)
    assert float(w[20] / w[22]) == pytest.approx(4.0)  # 2 pulling away against 8 waiting
    assert float(half(ps, tg)[20] / half(ps, tg)[22]) == pytest.approx(2.0)
    # Driving frames, waits with no start to balance against and unseen stops weigh alike.
    assert len({round(float(x), 6) for x in w[[0, 22, 30, 34, 35]]}) == 1
    assert float(w[22]) < 1.0 < float(w[20])
    # A bin is decided by the target: the same stop with a slow creep is a wait.
    creep = full(ps[20:21], torch.tensor([START_MPS]))
    assert float(creep[0]) == pytest.approx(float(w[22]))
    assert torch.allclose(StartBalance(speeds, target, 0.0)(ps, tg), torch.ones(36))
    with pytest.raises(ValueError):
        StartBalance(speeds, target, -1.0)


def test_sqrt_speed_loss_weighs_slow_errors_and_pulls_a_stop_mix_below_its_mean():
    from nova_data.drive.model.losses import SQRT_SPEED_OFFSET, LossWeights, speed_code, total_loss

    v = torch.tensor([-0.01, 0.0, 0.02, 0.5, 1.0])
    code = speed_code(v, "sqrt")
    assert abs(float(code[1])) < 1e-6 and torch.all(code[1:] > code[:-1])  # monotone, 0 at 0
    assert torch.equal(speed_code(v, "linear"), v)
    slope_at_0 = 1 / (2 * SQRT_SPEED_OFFSET**0.5)
    assert float(code[0]) == pytest.approx(-0.01 * slope_at_0)  # the tangent below 0
    with pytest.raises(ValueError):
        speed_code(v, "log")
    # Waiting at a stop line (three frames at 0) mixed with pulling away (0.06 = 0.9 m/s):
    # the best single prediction is the mean (0.225 m/s) under the linear loss, and below
    # the rule's 0.3 m/s under the sqrt code by a wider margin.
    weights = LossWeights(smoothness=0.0, collision=0.0, rationale=0.0)
    kw = {"prev_out": None, "v_max_mps": 15.0, "wheelbase_m": 2.588}
    target = torch.tensor([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.06]])
    grid = torch.linspace(0.0, 0.06, 601)

    def best(space: str) -> float:
        losses = [
            total_loss(
                {"action": torch.tensor([[0.0, float(g)]] * 4)},
                {"action": target},
                weights,
                speed_space=space,
                **kw,
            )[1]["action"]
            for g in grid
        ]
        return float(grid[int(torch.tensor(losses).argmin())]) * 15.0

    assert best("linear") == pytest.approx(0.225, abs=0.002)
    assert best("sqrt") < 0.15


def test_cosine_schedule_runs_from_lr_to_a_twentieth_and_depends_on_the_step_only():
    from nova_data.drive.model.train import TrainConfig, learning_rate

    cos = TrainConfig.of(data=".", out=".", lr=1e-3, steps=11, lr_schedule="cosine")
    lrs = [learning_rate(cos, s, 11) for s in range(11)]
    assert lrs[0] == pytest.approx(1e-3) and lrs[-1] == pytest.approx(5e-5)
    assert lrs[5] == pytest.approx((1e-3 + 5e-5) / 2)
    assert all(a > b for a, b in zip(lrs, lrs[1:]))
    flat = TrainConfig.of(data=".", out=".", lr=1e-3, steps=11)
    assert {learning_rate(flat, s, 11) for s in range(11)} == {1e-3}
    with pytest.raises(ConfigError):
        TrainConfig.of(data=".", out=".", lr_schedule="step")


def test_balance_steer_option_trains_and_is_recorded(built_dataset, tmp_path):
    out = tmp_path / "balanced"
    args = ["train", "--data", str(built_dataset), "--out", str(out), "--steps", "2"]
    extra = ["--batch-size", "4", "--balance-steer", "0.5", "--lr-schedule", "cosine"]
    result = CliRunner().invoke(cli, [*args, *extra, "--lr", "1e-3", "--speed-loss", "sqrt"])
    assert result.exit_code == 0, result.output
    train_cfg = json.loads((out / "config.json").read_text())["train"]
    assert train_cfg["balance_steer"] == 0.5 and train_cfg["lr_schedule"] == "cosine"
    assert train_cfg["speed_loss"] == "sqrt"
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["lr"] for r in rows if "lr" in r] == pytest.approx([1e-3, 5e-5])
    bad = CliRunner().invoke(cli, [*args, "--balance-steer", "2"])
    assert bad.exit_code != 0 and "balance-steer" in bad.output


def test_without_a_terminal_the_loss_is_logged_every_n_steps(built_dataset, tmp_path):
    args = ["train", "--data", str(built_dataset), "--out", str(tmp_path / "r"), "--steps", "5"]
    result = CliRunner().invoke(cli, [*args, "--batch-size", "4", "--log-every", "2"])
    assert result.exit_code == 0, result.output
    logged = [line.split(":")[0] for line in result.stderr.splitlines() if line.startswith("step")]
    assert logged == ["step 2/5", "step 4/5", "step 5/5"]  # and the last


def test_ego_history_token_sees_only_how_long_the_ego_has_stood_still():
    torch.manual_seed(0)
    model = NovaDrive(replace(PRESETS["tiny"], ego_history=True)).eval()

    def action(*past: list[float]) -> torch.Tensor:
        batch = _batch()
        batch["past_speed"] = torch.tensor(past)
        with torch.no_grad():
            return model(batch)["action"]

    cruising = action([5.0] * 10, [8.0] * 10)
    # Moving now: its speeds and whether it stopped earlier are not shown (no copycat).
    assert torch.equal(cruising, action([5.0] * 10, [1.0] + [0.0] * 9))
    # Standing still for the last 3 s is, and differs from 1 s.
    waited = action([0.0] * 6 + [5.0] * 4, [0.0] * 6 + [5.0] * 4)
    assert not torch.allclose(cruising, waited)
    assert not torch.allclose(waited, action([0.0] * 2 + [5.0] * 8, [0.0] * 2 + [5.0] * 8))
    # Only the current stop counts: an earlier one, 2 s back, does not add to it.
    assert torch.equal(
        action([0.0] * 2 + [5.0] * 8, [0.0] * 2 + [5.0] * 8),
        action([0.0] * 2 + [5.0] * 2 + [0.0] * 6, [0.0] * 2 + [5.0] * 8),
    )
    with pytest.raises(KeyError, match="past_speed_mps"):
        model(_batch())
    # Runs without the token keep the parameter shapes they were saved with.
    assert NovaDrive(PRESETS["tiny"]).type_embed.num_embeddings == 6


def test_ego_min_stop_steps_hides_a_stop_until_it_has_lasted():
    torch.manual_seed(0)
    cfg = replace(PRESETS["tiny"], ego_history=True, ego_min_stop_steps=3)
    token = NovaDrive(cfg).eval().ego

    def tok(stopped_steps: int) -> torch.Tensor:
        with torch.no_grad():
            return token(torch.tensor([[0.0] * stopped_steps + [5.0] * (10 - stopped_steps)]))

    # Stops of 1 and 2 past steps (0.5 s, 1 s) look like driving; from 3 steps on they show.
    assert torch.equal(tok(0), tok(1)) and torch.equal(tok(0), tok(2))
    assert not torch.allclose(tok(2), tok(3)) and not torch.allclose(tok(3), tok(6))
    with pytest.raises(ConfigError, match="ego_min_stop_steps"):
        replace(PRESETS["tiny"], ego_min_stop_steps=11)
    from nova_data.drive.model.train import TrainConfig

    with pytest.raises(ConfigError, match="only means something with ego_history"):
        TrainConfig.of(data="d", out="o", ego_min_stop_steps=3)
    with pytest.raises(ConfigError, match="balance_start: only means something"):
        TrainConfig.of(data="d", out="o", balance_start=1.0)


def test_ego_history_needs_contract_v2_shards(built_dataset):
    import dataclasses

    from nova_data.drive.model.train import model_config_for
    from nova_data.reading.dataset import read_manifest

    manifest = read_manifest(built_dataset)
    cfg = model_config_for("tiny", manifest, None, ego_history=True)
    assert cfg.ego_history and cfg.past_steps == manifest.dims["past_steps"] == 10
    dims = {k: v for k, v in manifest.dims.items() if k != "past_steps"}
    v1 = dataclasses.replace(manifest, schema_version=1, dims=dims)
    with pytest.raises(ConfigError, match="v1 and have no past_speed_mps"):
        model_config_for("tiny", v1, None, ego_history=True)
    assert not model_config_for("tiny", v1, None).ego_history  # the default still trains


def test_ego_history_model_trains_and_drives_on_its_own_past_speeds(built_dataset, tmp_path):
    """Trained with --ego-history, the model drives in closed loop fed the speeds it has
    driven (past_speeds over the controller's history, the records' definition)."""
    from nova_data.drive.scoring.closed_loop import run_episodes
    from nova_data.drive.scoring.controllers import ModelDriver

    run = tmp_path / "run"
    args = ["train", "--data", str(built_dataset), "--out", str(run), "--steps", "1"]
    options = ["--batch-size", "4", "--ego-history", "--speed-target", "next"]
    options += ["--ego-min-stop-steps", "2", "--balance-start", "1"]
    result = CliRunner().invoke(cli, [*args, *options])
    assert result.exit_code == 0, result.output
    config = json.loads((run / "config.json").read_text())
    assert config["model"]["ego_history"] is True and config["train"]["speed_target"] == "next"
    assert config["train"]["balance_start"] == 1.0
    assert config["model"]["ego_min_stop_steps"] == 2
    driver = ModelDriver.from_run(run)
    seen = []
    predict = driver.policy.predict

    def spy(sample):
        seen.append(sample["past_speed"].clone())
        return predict(sample)

    driver.policy.predict = spy
    run_episodes(driver, 1, render=True, max_episode_s=1.0)
    assert len(seen) == len(driver.history_t) >= 10
    # Every past step of the first control step is the start speed (held before it);
    # later, the step 0.5 s back is the speed driven then.
    assert torch.all(seen[0] == float(driver.history_v[0]))
    assert float(seen[-1][0]) == pytest.approx(
        float(np.interp(driver.history_t[-1] - 0.5, driver.history_t, driver.history_v)),
        abs=1e-5,
    )


def test_next_speed_target_is_the_mean_speed_over_the_first_future_step():
    from nova_data.drive.model.losses import target_actions

    action = torch.tensor([[0.1, 0.0], [0.0, 0.5], [0.2, 0.3]])
    future = torch.zeros(3, 8, 3)
    future[0, 0, :2] = torch.tensor([0.3, 0.4])  # 0.5 m in 0.5 s: 1 m/s, pulling away
    future[1, 0, 0] = 30.0  # faster than v_max: clipped to 1
    valid = torch.ones(3, 8, dtype=torch.bool)
    valid[2, 0] = False  # the log ends: its own speed is kept
    out = target_actions(action, future, valid, "next", step_s=0.5, v_max_mps=15.0)
    assert torch.allclose(out, torch.tensor([[0.1, 1.0 / 15.0], [0.0, 1.0], [0.2, 0.3]]))
    assert target_actions(action, future, valid, "now", step_s=0.5, v_max_mps=15.0) is action
    with pytest.raises(ValueError, match="speed target"):
        target_actions(action, future, valid, "later", step_s=0.5, v_max_mps=15.0)


def test_goal_skip_adds_a_function_of_the_goal_values_that_starts_at_zero(built_dataset, tmp_path):
    torch.manual_seed(0)
    model = NovaDrive(replace(PRESETS["tiny"], goal_skip=True)).eval()
    batch = _batch()
    with torch.no_grad():
        assert torch.equal(model.goal_skip(batch["goal_ids"]), torch.zeros(2, 2))
        torch.nn.init.normal_(model.goal_skip.mlp[-1].weight)  # as if trained
        with_skip = model(batch)["action"]
        skip = model.goal_skip(batch["goal_ids"])
        model.goal_skip, saved = None, model.goal_skip
        assert torch.allclose(with_skip, model(batch)["action"] + skip)
        model.goal_skip = saved
    # It reads the values: neighbouring yaw bins give nearby outputs, far ones differ.
    from nova_data.features.goals import GoalTokenizer

    tok = GoalTokenizer(8)
    ids = [
        torch.tensor(tok.encode(f"<goal> east=1.0m, north=10.0m, yaw={y}° </goal>"))
        for y in (0, 1, 60)
    ]
    with torch.no_grad():
        out = [model.goal_skip(i[None].long())[0] for i in ids]
    assert (out[0] - out[1]).abs().max() < (out[0] - out[2]).abs().max()
    # The no-goal-tokens ablation has no path from the goal at all.
    assert (
        NovaDrive(
            replace(apply_ablation(PRESETS["tiny"], "no-goal-tokens"), goal_skip=True)
        ).goal_skip
        is None
    )
    with pytest.raises(ConfigError, match="goal_skip"):
        replace(PRESETS["tiny"], goal_skip=True, goal_value_code=False)
    # Trained from the CLI, recorded in the run and loaded back by the policy.
    run = tmp_path / "skip"
    args = ["train", "--data", str(built_dataset), "--out", str(run), "--steps", "1"]
    result = CliRunner().invoke(cli, [*args, "--batch-size", "4", "--goal-skip"])
    assert result.exit_code == 0, result.output
    assert json.loads((run / "config.json").read_text())["model"]["goal_skip"] is True
    policy = Policy.load(run)
    assert policy.model.goal_skip is not None
    assert len(policy.predict(ShardDataset(built_dataset)[0])) == 1


def test_train_on_two_dataset_folders(built_dataset, tmp_path):
    """`train --data A --data B` trains on both as one (here the same records twice: a
    2-step epoch of batch 21 becomes 21 + 21 samples), and the run drives."""
    import shutil

    from nova_data.drive.scoring.controllers import ModelDriver

    other = tmp_path / "other"
    shutil.copytree(built_dataset, other, ignore=shutil.ignore_patterns("_source"))
    run = tmp_path / "run"
    args = ["train", "--data", str(built_dataset), "--data", str(other), "--out", str(run)]
    result = CliRunner().invoke(cli, [*args, "--epochs", "1", "--batch-size", "21"])
    assert result.exit_code == 0, result.output
    config = json.loads((run / "config.json").read_text())
    assert config["train"]["data"] == [str(built_dataset.resolve()), str(other.resolve())]
    assert json.loads((run / "summary.json").read_text())["steps"] == 2
    driver = ModelDriver.from_run(run)
    assert driver.cfg.image_size == (64, 64)  # the shards' record config, from the first


def test_a_run_folder_is_scored_without_its_training_shards(built_dataset, tmp_path):
    """config.json holds the record config, so `score` builds the model's records the way
    its shards were built after they are gone; a run from before that reads the manifest,
    and says which one it needs when it is not there."""
    import shutil

    from nova_data.drive.scoring.controllers import ModelDriver

    shards = tmp_path / "shards"
    shutil.copytree(built_dataset, shards, ignore=shutil.ignore_patterns("_source"))
    manifest = json.loads((shards / "manifest.json").read_text())
    run = tmp_path / "run"
    args = ["train", "--data", str(shards), "--out", str(run), "--steps", "1"]
    result = CliRunner().invoke(cli, [*args, "--batch-size", "4"])
    assert result.exit_code == 0, result.output
    config = json.loads((run / "config.json").read_text())
    assert config["record"] == manifest["config"]["record"]
    old_style = tmp_path / "old_run"
    shutil.copytree(run, old_style)
    del config["record"]
    (old_style / "config.json").write_text(json.dumps(config))
    # Before the shards go, the old-style run reads the same config from their manifest.
    assert ModelDriver.from_run(old_style).cfg == ModelDriver.from_run(run).cfg
    shutil.rmtree(shards)
    driver = ModelDriver.from_run(run)
    assert driver.cfg.image_size == (64, 64)
    with pytest.raises(ConfigError, match=r"manifest\.json"):
        ModelDriver.from_run(old_style)


def test_future_loss_is_zero_on_the_path_and_skips_steps_past_the_log():
    from nova_data.drive.model.heads import future_loss

    future = torch.zeros(1, 4, 3)
    future[0, :, 0] = torch.tensor([2.0, 4.0, 6.0, 8.0])  # straight ahead at 4 m/s
    future[0, :, 2] = 0.3  # the yaw is not predicted: it cannot change the loss
    valid = torch.tensor([[True, True, False, False]])
    path = future[..., :2].clone()
    assert future_loss(path, future, valid) == 0.0
    wrong = path.clone()
    wrong[0, 2:, 0] += 50.0  # wrong only where the log has ended: still 0
    assert future_loss(wrong, future, valid) == 0.0
    # 0.5 m off in x at both valid steps: quadratic below 1 m, in 10 m units, averaged
    # over the (x, y) values of the valid steps: 0.5 * 0.05^2 / 0.1 / 2 per step.
    wrong[0, :2, 0] += 0.5
    assert future_loss(wrong, future, valid) == pytest.approx(0.5 * 0.05**2 / 0.1 / 2)
    assert future_loss(path, future, torch.zeros(1, 4, dtype=torch.bool)) == 0.0


@pytest.fixture(scope="module")
def plain_run(built_dataset, tmp_path_factory):
    """A one-step run of the default model: the weights new parts are added to (--init)."""
    run = tmp_path_factory.mktemp("plain") / "run"
    args = ["train", "--data", str(built_dataset), "--steps", "1", "--batch-size", "4"]
    result = CliRunner().invoke(cli, [*args, "--out", str(run)])
    assert result.exit_code == 0, result.output
    return run


def test_future_head_trains_from_a_run_without_it_and_the_run_drives(
    built_dataset, plain_run, tmp_path
):
    run = tmp_path / "fut"
    common = ["train", "--data", str(built_dataset), "--steps", "1", "--batch-size", "4"]
    init = str(plain_run / "checkpoint.pt")
    args = [*common, "--out", str(run), "--init", init, "--future-loss", "0.5"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    model_cfg = json.loads((run / "config.json").read_text())["model"]
    assert model_cfg["future_head"] is True and model_cfg["future_steps"] == 8
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert rows[0]["future"] > 0 and "val_future" in rows[-1]
    # The new head started fresh; everything else is the base run's weights (one step of
    # Adam at lr 2e-4 moves a weight by at most ~2e-4).
    before = torch.load(init, weights_only=True)["model"]
    after = torch.load(run / "checkpoint.pt", weights_only=True)["model"]
    assert {k for k in after if k not in before} == {
        k for k in after if k.startswith("future_head.")
    }
    assert all((after[k] - before[k]).abs().max() < 1e-3 for k in before if k in after)
    policy = Policy.load(run)
    assert policy.model.future_head is not None
    (pred,) = policy.predict(ShardDataset(built_dataset)[0])
    assert pred["future_xy_m"].shape == (8, 2) and np.isfinite(pred["future_xy_m"]).all()
    # Weights of another model are refused, naming the checkpoint.
    other = [*common, "--out", str(tmp_path / "bad"), "--init", init, "--ego-history"]
    result = CliRunner().invoke(cli, other)
    assert result.exit_code != 0 and init in result.output and "do not fit" in result.output


def test_colour_pool_starts_at_zero_and_sees_a_lamp_anywhere_in_its_cell(
    built_dataset, plain_run, tmp_path
):
    from nova_data.drive.model.colour_pool import ColourPool

    torch.manual_seed(0)
    model = NovaDrive(replace(PRESETS["tiny"], colour_pool=True)).eval()
    batch = _batch()
    with torch.no_grad():
        with_pool = model(batch)["action"]
        model.colour_pool, pool = None, model.colour_pool
        assert torch.equal(with_pool, model(batch)["action"])  # zero at initialisation
        torch.nn.init.normal_(pool.proj.weight)  # as if trained
        grey = torch.full((1, 3, 64, 64), 90, dtype=torch.uint8)

        def lamp(row: int, col: int) -> torch.Tensor:
            image = grey.clone()
            image[0, :, row : row + 3, col : col + 2] = torch.tensor([235, 30, 25])[:, None, None]
            return pool(model.vision.pixels(image))

        # A red plate moved within a 16 x 16 px cell of the 64 px image (clear of the
        # image border, whose zero padding the convolutions see): the same features;
        # in another cell (below the horizon, where cars are): different ones.
        assert torch.allclose(lamp(4, 20), lamp(9, 27), atol=1e-5)
        assert not torch.allclose(lamp(4, 20), lamp(40, 20), atol=1e-3)
        assert not torch.allclose(lamp(4, 20), pool(model.vision.pixels(grey)), atol=1e-3)
    assert isinstance(pool, ColourPool)
    # Trained from the CLI on top of a run without it, recorded in the run, and it drives.
    run = tmp_path / "pool"
    common = ["train", "--data", str(built_dataset), "--steps", "1", "--batch-size", "4"]
    args = [*common, "--out", str(run), "--init", str(plain_run / "checkpoint.pt"), "--colour-pool"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert json.loads((run / "config.json").read_text())["model"]["colour_pool"] is True
    policy = Policy.load(run)
    assert policy.model.colour_pool is not None
    assert len(policy.predict(ShardDataset(built_dataset)[0])) == 1
