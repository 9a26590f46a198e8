"""export --map-text: the map in words from the vector columns, facts and phrasing."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.export.conversation import load_template, render
from nova_data.export.map_text import map_facts
from nova_data.features.map_vectors import MapVectorConfig, map_vectors
from nova_data.map_elements import MapElement, MapElements

CFG = MapVectorConfig(enabled=True)


def _record(elements: list[MapElement]) -> dict:
    return map_vectors(MapElements.build(elements, "test"), 0.0, 0.0, 0.0, CFG)


def test_facts_of_a_road_with_a_junction_and_a_crossing_ahead():
    record = _record(
        [
            # Two lanes the ego's way (one under it), one the other way.
            MapElement(
                "lane_centerline", "mine", [(-20.0, 0.0), (20.0, 0.0)], successors=("l", "s")
            ),
            MapElement("lane_centerline", "next", [(-20.0, 3.5), (20.0, 3.5)]),
            MapElement("lane_centerline", "back", [(20.0, -3.5), (-20.0, -3.5)]),
            MapElement("lane_centerline", "l", [(20.0, 0.0), (28.0, 6.0)], predecessors=("mine",)),
            MapElement("lane_centerline", "s", [(20.0, 0.0), (29.0, 0.0)], predecessors=("mine",)),
            MapElement("ped_crossing", "x", [(12, -4), (15, -4), (15, 4), (12, 4), (12, -4)]),
            MapElement("stop_line", "far-left", [(8, 6), (9, 6), (9, 9), (8, 9), (8, 6)]),
        ]
    )
    facts = map_facts(record, CFG.range_x_m)
    assert facts.lanes == 2 and facts.junction_m == pytest.approx(20.0, abs=1e-4)
    assert facts.crossing_m == pytest.approx(12.0, abs=0.5) and facts.stop_line_m is None
    text = render(load_template(), {**record, **_TURN}, map_reach_m=30.0).user
    assert "Map: 2 lane(s) go your way here; lanes split or merge in 20 m; a pedestrian " in text
    assert "no stop line within 30 m." in text


_TURN = {"goal_prompt": "<goal>", "rationale": "r", "steer_rad": 0.0, "speed_mps": 1.0}


def test_a_lane_that_leaves_the_window_has_no_junction_in_it():
    record = _record([MapElement("lane_centerline", "long", [(-50.0, 0.0), (80.0, 0.0)])])
    facts = map_facts(record, CFG.range_x_m)
    assert facts.lanes == 1 and facts.junction_m is None and facts.crossing_m is None


def test_without_the_option_the_user_turn_is_unchanged():
    template = load_template()
    assert "{map_text}" in template["user"]
    plain = render(template, _TURN).user
    assert "Map:" not in plain and plain.startswith("<image> is the front camera image.\nGoal:")


def test_export_map_text_words_every_record_and_needs_vector_shards(
    vector_build, nuscenes_root, tmp_path
):
    result = CliRunner().invoke(
        cli,
        ["export", str(vector_build), "--to", "llava", "--out", str(tmp_path / "e"), "--map-text"],
    )
    assert result.exit_code == 0, result.output
    entries = json.loads((tmp_path / "e" / "train.json").read_text())
    lines = [e["conversations"][0]["value"] for e in entries]
    assert lines and all("\nMap: " in t for t in lines)
    assert any("lane(s) go your way" in t for t in lines)
    plain = tmp_path / "plain"
    built = CliRunner().invoke(
        cli,
        ["build-shards", "--root", str(nuscenes_root), "--out", str(plain), "--workers", "1"],
    )
    assert built.exit_code == 0, built.output
    refused = CliRunner().invoke(
        cli, ["export", str(plain), "--to", "llava", "--out", str(tmp_path / "r"), "--map-text"]
    )
    assert refused.exit_code == 3 and "build the shards with --map-vectors" in refused.output
