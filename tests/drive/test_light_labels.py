"""The light ahead (town/world/signals.LightsAhead), its labels per record and the light head."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from cli.main import cli
from nova_data.drive.model.config import LIGHT_CLASSES
from nova_data.drive.model.heads import light_loss
from nova_data.drive.model.light_labels import LightLabels, inverse_sqrt_class_weights
from nova_data.errors import ConfigError
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_export import BASE_TIMESTAMP_US, SCENE_SPACING_US, scene_time_s
from nova_data.town.world.polyline import heading_at, point_at
from nova_data.town.world.signals import GREEN_S, LightsAhead, light_phase
from nova_data.town.world.town import Town


@pytest.fixture(scope="module")
def network():
    return Town.generate(TownConfig(), 0).network


def _before_line(net, line_id: str, metres: float) -> tuple[float, float, float]:
    """(x, y, yaw) of a car ``metres`` before ``line_id`` on its first lane, facing it."""
    stop = net.stop_lines[line_id]
    lane_id = next(iter(stop.stop_s_m))
    line = net.lanes[lane_id].centerline
    s = stop.stop_s_m[lane_id] - metres
    x, y = point_at(line, s)
    return float(x), float(y), float(heading_at(line, s))


def test_lights_ahead_names_the_light_of_the_line_the_car_faces(network):
    lights = LightsAhead(network)
    signalled = [k for k, v in network.stop_lines.items() if v.kind == "TRAFFIC_LIGHT"]
    assert signalled and len(lights.ids) == len(signalled)
    line_id = signalled[0]
    # A time at which it is green, and one 15 s later, when another approach has green.
    t_green = next(t / 4 for t in range(400) if light_phase(network, line_id, t / 4)[0] == "GREEN")
    t_red = t_green + GREEN_S + 5.0
    assert light_phase(network, line_id, t_red)[0] == "RED"
    x, y, yaw = _before_line(network, line_id, 12.0)
    for t, colour in ((t_green, "GREEN"), (t_red, "RED")):
        state, before = lights(x, y, yaw, t)
        assert state == colour and before == pytest.approx(12.0, abs=0.2)
    # Turned around, past the line, or beyond the horizon: no light ahead. Stop signs
    # are not lights.
    assert lights(x, y, yaw + math.pi, t_red) is None
    px, py, pyaw = _before_line(network, line_id, -3.0)
    assert lights(px, py, pyaw, t_red) is None
    fx, fy, fyaw = _before_line(network, line_id, 60.0)
    far = lights(fx, fy, fyaw, t_red)
    assert far is None or far[1] <= 45.0  # another line of the route may be nearer
    sign = next(k for k, v in network.stop_lines.items() if v.kind == "STOP_SIGN")
    sx, sy, syaw = _before_line(network, sign, 5.0)
    near = lights(sx, sy, syaw, t_red)
    assert near is None or near[1] > 5.0


def test_scene_time_is_the_clock_of_the_scene_a_timestamp_belongs_to():
    assert scene_time_s(BASE_TIMESTAMP_US + 2 * SCENE_SPACING_US + 7_500_000) == 7.5
    assert scene_time_s(BASE_TIMESTAMP_US) == 0.0


def test_light_loss_weights_classes_and_is_small_when_right():
    labels = torch.tensor([0, 0, 0, 3])
    right = torch.full((4, 4), -10.0)
    right[torch.arange(4), labels] = 10.0
    assert light_loss(right, labels) < 1e-6
    wrong = torch.zeros(4, 4)
    wrong[:, 0] = 5.0  # says "none" everywhere: only the red frame is wrong
    heavy_red = torch.tensor([1.0, 1.0, 1.0, 10.0])
    assert light_loss(wrong, labels, heavy_red) > 2 * light_loss(wrong, labels)


def test_class_weights_lift_rare_classes_by_the_square_root_and_keep_the_mean_at_one():
    # 90 none, 9 red, 1 green, no yellow (the town's shape: most frames see no light).
    labels = torch.tensor([0] * 90 + [3] * 9 + [1])
    w = inverse_sqrt_class_weights(labels, len(LIGHT_CLASSES))
    assert w.shape == (4,)
    assert float(w[labels].mean()) == pytest.approx(1.0)
    assert float(w[3] / w[0]) == pytest.approx(math.sqrt(90 / 9))
    assert float(w[1] / w[3]) == pytest.approx(3.0)
    assert float(w[2]) == pytest.approx(float(w[1]))  # no frames: weighted as one frame
    assert torch.equal(inverse_sqrt_class_weights(torch.tensor([2, 2]), 4)[2], torch.tensor(1.0))


def test_light_labels_refuse_shards_of_real_format_logs(built_dataset):
    # built_dataset was built with --source nuscenes: what its logs recorded is all there is.
    with pytest.raises(ConfigError, match="no light state"):
        LightLabels(built_dataset)


def test_town_shards_get_a_label_per_record_and_the_light_head_trains(town_shards, tmp_path):
    from nova_data import ShardDataset

    labels = LightLabels(town_shards)
    rows = ShardDataset(town_shards, columns=["timestamp_us", "ego_pose"], transform=None)
    assert sum(labels.counts.values()) == len(rows) == len(labels.by_id)
    ids = [rows[i]["record_id"] for i in range(len(rows))]
    got = labels(ids)
    assert got.dtype == torch.long and got.shape == (len(rows),)
    assert ((got >= 0) & (got < len(LIGHT_CLASSES))).all()
    with pytest.raises(ConfigError, match="no light label"):
        labels(["synthetic/nowhere/0/000000"])
    run = tmp_path / "run"
    args = ["train", "--data", str(town_shards), "--out", str(run), "--steps", "2"]
    result = CliRunner().invoke(cli, [*args, "--batch-size", "4", "--light-loss", "0.5"])
    assert result.exit_code == 0, result.output
    assert json.loads((run / "config.json").read_text())["model"]["light_head"] is True
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert all(np.isfinite(r["light"]) and r["light"] > 0 for r in rows if "loss" in r)
    summary = json.loads((run / "summary.json").read_text())
    assert 0.0 <= summary["val_light_acc"] <= 1.0
    assert summary["light_label_counts"] == labels.counts
    # The run loads and drives; the head's reading comes with each prediction.
    from nova_data.drive.model.inference import Policy

    (pred,) = Policy.load(run).predict(ShardDataset(town_shards)[0])
    assert pred["light"] in LIGHT_CLASSES
    assert sum(pred["light_probs"].values()) == pytest.approx(1.0, abs=1e-5)


def test_light_loss_on_real_format_shards_is_refused_from_the_cli(built_dataset, tmp_path):
    args = ["train", "--data", str(built_dataset), "--out", str(tmp_path / "r"), "--steps", "1"]
    result = CliRunner().invoke(cli, [*args, "--light-loss", "1"])
    assert result.exit_code != 0 and "no light state" in result.output
    assert str(built_dataset) in result.output


@pytest.fixture(scope="module")
def lit_shards(small_record_config, tmp_path_factory):
    """Another town (seed 1) with lights at its 3-way junctions too: drives that meet lights."""
    from nova_data.build import BuildConfig, build_shards

    lit = tmp_path_factory.mktemp("lit") / "lit"
    cfg = BuildConfig(
        out=lit,
        source_options={"scenes": 2, "duration_s": 2.0, "seed": 1, "three_way": "traffic_light"},
        record=small_record_config,
    )
    assert not build_shards(cfg).errors
    return lit


def test_two_towns_built_apart_keep_their_own_labels_for_the_same_record_ids(
    town_shards, lit_shards, tmp_path
):
    # Two towns name their logs alike, so their record ids repeat: the label is looked up by
    # (folder, id), and training on both folders with the light head works.
    from nova_data import ShardDataset

    lit = lit_shards
    both, plain, lit_only = (
        LightLabels([town_shards, lit]),
        LightLabels(town_shards),
        LightLabels(lit),
    )
    ids = [ShardDataset(lit, transform=None)[i]["record_id"] for i in range(len(lit_only.by_id))]
    assert all((0, r) in both.by_id for r in ids)  # every id of one town is in the other
    assert torch.equal(both(ids, [0] * len(ids)), plain(ids))
    assert torch.equal(both(ids, [1] * len(ids)), lit_only(ids))
    assert not torch.equal(plain(ids), lit_only(ids))  # the same ids, other lights
    with pytest.raises(ValueError, match="folder"):
        both(ids)
    run = tmp_path / "run"
    args = ["train", "--data", str(town_shards), "--data", str(lit), "--out", str(run)]
    result = CliRunner().invoke(
        cli, [*args, "--steps", "2", "--batch-size", "4", "--light-loss", "1"]
    )
    assert result.exit_code == 0, result.output
    counts = json.loads((run / "summary.json").read_text())["light_label_counts"]
    assert counts == {k: plain.counts[k] + lit_only.counts[k] for k in LIGHT_CLASSES}


@pytest.mark.parametrize("which", ["town_shards", "lit_shards"])
def test_the_light_column_is_the_towns_light_at_the_records_pose_and_time(which, request):
    """light_ahead, written by the town source at build time, is what LightsAhead of the
    same town says at each record's pose and scene time."""
    from nova_data import ShardDataset
    from nova_data.geometry.quaternion import rotation_from_quaternion, yaw_from_rotation
    from nova_data.town.source import TownSourceOptions
    from nova_data.town.world.signals import LightsAhead
    from nova_data.town.world.town import Town

    shards = request.getfixturevalue(which)
    built = ShardDataset(shards, transform=None).shards.manifest.config["source_options"]
    options = TownSourceOptions(**{**built, "grid": tuple(built["grid"])})
    town = Town.generate(options.town_config(sweep_files=False, cameras="front"), options.seed)
    lights = LightsAhead(town.network)
    rows = ShardDataset(shards, columns=["light_ahead", "timestamp_us", "ego_pose"], transform=None)
    states = set()
    for i in range(len(rows)):
        r = rows[i]
        pose = np.asarray(r["ego_pose"], np.float64)
        yaw = yaw_from_rotation(rotation_from_quaternion(pose[3:7]))
        ahead = lights(pose[0], pose[1], yaw, scene_time_s(r["timestamp_us"]))
        assert r["light_ahead"] == ("none" if ahead is None else ahead[0].lower()), i
        states.add(r["light_ahead"])
    if which == "lit_shards":
        assert states != {"none"}  # these drives meet lights
