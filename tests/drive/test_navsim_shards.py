"""EPDMS over built shards: a town build whose routes meet traffic lights (red ones
included), scored for the reference rows by the library and by ``nova-data score``; the
scenes built from the records (agents, the raster's drivable area, red steps) checked
against the records they come from."""

from __future__ import annotations

import json
import math
from collections import defaultdict

import numpy as np
import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.build import BuildConfig, build_shards
from nova_data.drive.scoring.navsim.scene import NAVSIM_COLUMNS, episode_scenes
from nova_data.drive.scoring.navsim.shards import WHEELBASE_M, score_navsim_shards
from nova_data.features.depth import DepthConfig
from nova_data.features.map_vectors import MapVectorConfig
from nova_data.reading.dataset import ShardDataset
from nova_data.records import RecordConfig

EXPERT, CV = "expert (logged future)", "constant velocity"


@pytest.fixture(scope="module")
def lights_build(tmp_path_factory):
    """Two 20 s town drives (seed 1) where 3-way junctions have lights too, with vectors."""
    out = tmp_path_factory.mktemp("navsim") / "town"
    record = RecordConfig(
        image_size=(64, 64),
        depth=DepthConfig(width=320, height=180),
        map_vectors=MapVectorConfig(enabled=True),
    )
    options = {"scenes": 2, "seed": 1, "three_way": "traffic_light"}
    result = build_shards(BuildConfig(out=out, source_options=options, record=record, workers=2))
    assert not result.errors and not result.failed
    return out


@pytest.fixture(scope="module")
def scored(lights_build):
    return score_navsim_shards(lights_build, {})


def _episodes(root):
    names = ShardDataset(root, transform=None, columns=["record_id"]).shards.contract.names
    ds = ShardDataset(root, transform=None, columns=[c for c in NAVSIM_COLUMNS if c in names])
    episodes = defaultdict(list)
    for i in range(len(ds)):
        r = ds[i]
        episodes[r["episode_id"]].append(r)
    return ds, episodes


def test_the_expert_is_charged_nothing_but_comfort_and_scores_above_constant_velocity(scored):
    expert, cv = scored[EXPERT]["all"], scored[CV]["all"]
    assert expert["records"] == cv["records"] > 50
    for k in (
        "no_at_fault_collisions",
        "drivable_area_compliance",
        "driving_direction_compliance",
        "traffic_light_compliance",
        "ego_progress",
        "time_to_collision_within_bound",
        "lane_keeping",
    ):
        assert expert[k] == 1.0, k
    assert expert["epdms"] > 0.95 and cv["epdms"] < expert["epdms"] - 0.1
    # The town records its lights: TLC is scored, and constant velocity runs some reds.
    assert expert["traffic_light_compliance_records"] == expert["records"]
    assert cv["traffic_light_compliance"] < 1.0
    assert set(scored[CV]["by_split"]) == {"train", "val"}
    assert len(scored[CV]["by_episode"]) == 2


def test_a_red_light_ahead_is_red_until_the_logged_ego_reaches_its_stop_line(lights_build):
    ds, episodes = _episodes(lights_build)
    layers = list(ds.shards.manifest.map_layers)
    reds = 0
    for rows in episodes.values():
        by_id = {r["record_id"]: r for r in rows}
        scenes, _ = episode_scenes(rows, layers, 0.5, WHEELBASE_M)
        for sc in scenes:
            if by_id[sc.record_id]["light_ahead"] != "red":
                assert not sc.red[0]
                continue
            if sc.stop_line is not None:
                reds += 1
                assert sc.red[0]  # red now, and the stop line lies ahead of the ego
                assert sc.stop_line.centroid.x > 0.0
    assert reds >= 5


def test_scene_agents_are_the_records_boxes_at_the_records_times(lights_build):
    ds, episodes = _episodes(lights_build)
    layers = list(ds.shards.manifest.map_layers)
    rows = sorted(next(iter(episodes.values())), key=lambda r: r["timestamp_us"])
    scenes, _ = episode_scenes(rows, layers, 0.5, WHEELBASE_M)
    sc = scenes[3]
    i = [r["record_id"] for r in rows].index(sc.record_id)
    here, there = rows[i], rows[i + 2]  # 1.0 s later: step 10
    assert there["timestamp_us"] - here["timestamp_us"] == 1_000_000

    def xyyaw(pose):
        x, y, _, w, qx, qy, qz = pose
        return x, y, math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))

    (x0, y0, h0), (x1, y1, h1) = xyyaw(here["ego_pose"]), xyyaw(there["ego_pose"])
    checked = 0
    for a in there["agents"]:
        k = sc.track_ids.index(a["track_id"])
        wx = x1 + math.cos(h1) * a["x_m"] - math.sin(h1) * a["y_m"]
        wy = y1 + math.sin(h1) * a["x_m"] + math.cos(h1) * a["y_m"]
        ex = math.cos(h0) * (wx - x0) + math.sin(h0) * (wy - y0)
        ey = -math.sin(h0) * (wx - x0) + math.cos(h0) * (wy - y0)
        assert sc.present[k, 10]
        np.testing.assert_allclose(sc.agents[k, 10, :2], (ex, ey), atol=1e-6)
        checked += 1
    assert checked > 0


def test_the_drivable_area_is_the_records_raster(lights_build):
    ds, episodes = _episodes(lights_build)
    layers = list(ds.shards.manifest.map_layers)
    rows = next(iter(episodes.values()))
    scenes, _ = episode_scenes(rows, layers, 0.5, WHEELBASE_M)
    for sc in scenes:
        # The ego stands on the road; 200 m away no raster covers the point.
        assert sc.drivable(np.array([[0.0, 0.0], [200.0, 0.0]])).tolist() == [True, False]


def test_score_writes_epdms_and_says_when_the_shards_have_no_vectors(lights_build, tmp_path):
    out = tmp_path / "scores"
    args = ["score", "--data", str(lights_build), "--baselines", "--out", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "| EPDMS | PDMS (v1) | NC | DAC | DDC | TLC |" in result.output
    saved = json.loads((out / "open_loop_epdms.json").read_text())
    assert saved[EXPERT]["all"]["epdms"] > saved[CV]["all"]["epdms"]
    assert "NAVSIM scores" in (out / "open_loop.md").read_text()


def test_shards_without_vectors_get_no_epdms(town_shards, tmp_path):
    assert score_navsim_shards(town_shards, {}) is None
    out = tmp_path / "scores"
    args = ["score", "--data", str(town_shards), "--baselines", "--out", str(out)]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "no vector-map columns" in result.output and "--map-vectors" in result.output
    assert not (out / "open_loop_epdms.json").exists()


def test_a_nuscenes_build_has_no_light_states_so_tlc_is_not_available(vector_build):
    scored = score_navsim_shards(vector_build, {})
    expert = scored[EXPERT]["all"]
    assert expert["records"] > 0
    assert expert["traffic_light_compliance"] is None
    assert expert["traffic_light_compliance_records"] == 0
    assert expert["drivable_area_compliance"] == 1.0 and expert["no_at_fault_collisions"] == 1.0
    assert scored[EXPERT]["excluded"]["records_without_a_4s_logged_future"] > 0
