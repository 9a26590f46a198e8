"""Goal modes: the command, intent and route text from known routes, their round trips
through the built-in tokenizer, and one build serving every mode (features/route_goal.py,
features/goals.py, goal_view.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from nova_data.errors import ConfigError
from nova_data.features.goals import (
    GOAL_COLUMNS,
    GOAL_MODES,
    GoalConfig,
    GoalTokenizer,
    render_goal,
)
from nova_data.features.route_goal import COMMANDS, INTENTS, route_turns

CFG = GoalConfig()


def _turning_route(direction: int, radius=8.0, before=50.0, after=50.0):
    """East for ``before`` m, a quarter circle of ``radius`` turning left (+1) or right
    (-1), then ``after`` m straight; points every 0.5 m. Returns the path and the arc
    length of the middle of the bend."""
    pts = [(x, 0.0) for x in np.arange(0.0, before, 0.5)]
    for a in np.linspace(0.0, math.pi / 2, 40):
        pts.append((before + radius * math.sin(a), direction * radius * (1 - math.cos(a))))
    end = np.array(pts[-1])
    pts += [(end[0], end[1] + direction * d) for d in np.arange(0.5, after, 0.5)]
    return np.array(pts), before + radius * math.pi / 4


def _goal_at(route, s, ahead_m):
    """The route goal of an ego on the route at arc length s, heading along it."""
    xy = np.array([np.interp(s, route.arclength_m, route.path_xy[:, i]) for i in (0, 1)])
    nxt = np.array([np.interp(s + 0.5, route.arclength_m, route.path_xy[:, i]) for i in (0, 1)])
    yaw = math.atan2(*(nxt - xy)[::-1])
    return route.at(
        s,
        xy,
        yaw,
        ahead_m,
        intent_horizon_m=CFG.intent_horizon_m,
        command_lateral_m=CFG.command_lateral_m,
    )


@pytest.mark.parametrize(("direction", "name"), [(1, "left"), (-1, "right")])
def test_a_turn_gives_the_command_intent_and_route_text(direction, name):
    path, bend = _turning_route(direction)
    route = route_turns(path, CFG.turn_angle_deg, CFG.turn_window_m)
    assert len(route.stations_m) == 1 and route.stations_m[0] == pytest.approx(bend, abs=0.5)
    intent = "GO_LEFT" if direction == 1 else "GO_RIGHT"
    # Far from the bend: straight on, the turn named in the route text.
    far = _goal_at(route, 0.0, ahead_m=30.0)
    assert COMMANDS[far.command] == "straight" and INTENTS[far.intent] == "GO_STRAIGHT"
    values = {"goal_route_turn": far.turn, "goal_route_distance_m": far.distance_m}
    text = render_goal("route_text", values)
    n = int(text.split(" in ")[1].split(" m")[0])
    assert text == f"<goal> route: turn {name} in {n} m </goal>"
    assert abs(n - bend) <= CFG.spacing_m
    # 25 m before the bend at 10 m/s: the expert's point 3 s (30 m) on is in the bend.
    near = _goal_at(route, route.stations_m[0] - 25.0, ahead_m=30.0)
    assert COMMANDS[near.command] == name and INTENTS[near.intent] == intent
    assert near.distance_m == pytest.approx(25.0, abs=1e-6)
    # Past the bend: no turn left, the text says how far the route goes on.
    past = _goal_at(route, bend + 20.0, ahead_m=30.0)
    assert past.turn == 0 and COMMANDS[past.command] == "straight"
    assert past.distance_m == pytest.approx(route.length_m - bend - 20.0)
    text = render_goal("route_text", {"goal_route_turn": 0, "goal_route_distance_m": 41.0})
    assert text == "<goal> route: continue for 40 m </goal>"


def test_a_straight_road_and_a_gentle_bend_have_no_turn():
    straight = np.stack([np.linspace(0, 200, 401), np.zeros(401)], 1)
    assert len(route_turns(straight, 30.0, 20.0).stations_m) == 0
    a = np.linspace(0, 0.6, 200)  # radius 60 m: 19 degrees over 20 m
    gentle = np.stack([60 * np.sin(a), 60 * (1 - np.cos(a))], 1)
    assert len(route_turns(gentle, 30.0, 20.0).stations_m) == 0
    # A stop repeats points (zero-length segments): the same turns.
    path, _ = _turning_route(1)
    stopped = np.concatenate([path[:40], np.repeat(path[40:41], 10, 0), path[41:]])
    assert route_turns(stopped, 30.0, 20.0).stations_m == pytest.approx(
        route_turns(path, 30.0, 20.0).stations_m
    )


def _every_value():
    for command in range(3):
        yield {"goal_command": command}
    for intent in range(4):
        yield {"goal_intent": intent}
    for turn in range(3):
        for distance in (0.0, 2.4, 2.6, 40.0, 123.0, 999.0, 5000.0):
            yield {"goal_route_turn": turn, "goal_route_distance_m": distance}


@pytest.mark.parametrize("mode", GOAL_MODES)
def test_every_mode_round_trips_through_its_tokenizer(mode):
    tok = GoalTokenizer(8, mode)
    base = {"goal_east_m": 3.5, "goal_north_m": -10.5, "goal_yaw_deg": -12.0}
    base.update(goal_command=2, goal_intent=1, goal_route_turn=0, goal_route_distance_m=40.0)
    prompts = set()
    for values in _every_value():
        prompt = render_goal(mode, {**base, **values})
        ids = tok.encode(prompt)
        assert ids.shape == (8,) and ids.dtype == np.int32 and ids[0] == 1
        assert ids.max() < tok.vocab_size and 2 in ids
        assert render_goal(mode, {**base, **tok.decode_values(ids)}) == prompt
        prompts.add(prompt)
    # Route distances round to 5 m and stop at 1000 m: 0, 2.4 -> 0; 2.6 -> 5; 40; 123 ->
    # 125; 999, 5000 -> 1000: five texts for each of the three kinds.
    assert len(prompts) == {"waypoint": 1, "command": 3, "intent": 4, "route_text": 15}[mode]
    with pytest.raises(ValueError):
        tok.encode("<goal> something else </goal>")


def test_the_waypoint_vocabulary_and_ids_are_unchanged_by_the_modes():
    tok = GoalTokenizer(8)
    assert tok.vocab_size == 847
    prompt = render_goal("waypoint", {"goal_east_m": 1.0, "goal_north_m": -3.0, "goal_yaw_deg": 20})
    assert prompt == "<goal> east=1.0m, north=-3.0m, yaw=20° </goal>"
    # 4 specials; east bins of 0.5 m from -60 (241), north the same, yaw 1 degree from -180.
    east, north, yaw = 4 + 122, 4 + 241 + 114, 4 + 241 + 241 + 200
    assert tok.encode(prompt).tolist() == [1, east, north, yaw, 2, 0, 0, 0]
    others = GoalTokenizer(8, "command")
    assert others.vocab_size > tok.vocab_size  # the other modes' ids follow the waypoint's
    with pytest.raises(ConfigError, match="goal mode 'compass'"):
        GoalTokenizer(8, "compass")


def test_the_command_agrees_with_the_logged_future(built_dataset):
    """The command is the expert's position 3 s on, 2 m left or right: checked against the
    records' own future trajectory (the same point in the ego frame, as logged)."""
    from nova_data.reading.dataset import ShardDataset

    ds = ShardDataset(built_dataset, transform=None)
    checked = 0
    for i in range(len(ds)):
        r = ds[i]
        assert int(r["goal_intent"]) in (1, 2, 3)
        if not r["future_valid"][5]:
            continue
        lateral = float(r["future_xyyaw"][5, 1])
        if abs(abs(lateral) - CFG.command_lateral_m) < 0.1:
            continue  # on the threshold the smoothed route and the logged pose may differ
        want = "left" if lateral >= 2.0 else "right" if lateral <= -2.0 else "straight"
        assert COMMANDS[int(r["goal_command"])] == want, r["record_id"]
        checked += 1
    assert checked >= 3  # the 3 s scenes: one 3 s future each


def test_one_build_serves_every_mode_and_workers_agree(
    built_dataset, nuscenes_root3, small_record_config, tmp_path
):
    """A build in route_text mode with two workers: the same goal columns as the default
    (waypoint, one worker) build, its prompts those GoalView writes from the default
    build's records, and nothing else changed but the config hash."""
    from nova_data.build import BuildConfig, build_shards
    from nova_data.reading.dataset import ShardDataset
    from nova_data.reading.goal_view import GoalView

    record = replace(small_record_config, goal=replace(small_record_config.goal, mode="route_text"))
    out = tmp_path / "route"
    result = build_shards(
        BuildConfig(
            out=out,
            source="nuscenes",
            root=nuscenes_root3,
            record=record,
            split_by="log-hash",
            val_fraction=0.0,
            row_group_size=3,
            workers=2,
        )
    )
    assert not result.errors and not result.failed
    default = ShardDataset(built_dataset, transform=None)
    route = ShardDataset(out, transform=None)
    view = ShardDataset(built_dataset, transform=GoalView("route_text", goal_k=8, then=None))
    assert len(default) == len(route) > 0
    tok = GoalTokenizer(8, "route_text")
    for i in range(len(default)):
        a, b, v = default[i], route[i], view[i]
        assert a["record_id"] == b["record_id"]
        for name in GOAL_COLUMNS:
            assert a[name] == b[name], (name, a["record_id"])
        assert b["goal_prompt"].startswith("<goal> route: ")
        assert v["goal_prompt"] == b["goal_prompt"]
        assert (v["goal_token_ids"] == b["goal_token_ids"]).all()
        assert (tok.encode(b["goal_prompt"]) == b["goal_token_ids"]).all()
        for name in a:
            if name in ("goal_prompt", "goal_token_ids", "config_hash"):
                continue
            same = (
                np.array_equal(a[name], b[name])
                if isinstance(a[name], np.ndarray)
                else (a[name] == b[name])
            )
            assert same, (name, a["record_id"])


def test_a_run_trained_in_another_mode_is_driven_with_that_mode(town_shards, tmp_path):
    """train --goal-mode intent on waypoint shards: the run's record config and goal
    vocabulary are the intent mode's, and in closed loop the model is fed intent ids
    built from the episode's route."""
    import json

    from click.testing import CliRunner
    from nova_data_cli.main import cli

    from nova_data.drive.scoring.closed_loop import MODEL_TOWN, run_episodes
    from nova_data.drive.scoring.controllers import ModelDriver

    run = tmp_path / "run"
    args = ["train", "--data", str(town_shards), "--out", str(run), "--steps", "2"]
    result = CliRunner().invoke(cli, [*args, "--batch-size", "4", "--goal-mode", "intent"])
    assert result.exit_code == 0, result.output
    config = json.loads((run / "config.json").read_text())
    tok = GoalTokenizer(8, "intent")
    assert config["record"]["goal"]["mode"] == "intent"
    assert config["model"]["goal_vocab"] == tok.vocab_size
    driver = ModelDriver.from_run(run)
    seen = []
    predict = driver.policy.predict
    driver.policy.predict = lambda sample: (
        seen.append(sample["goal_ids"].tolist()) or predict(sample)
    )
    run_episodes(driver, 1, max_episode_s=1.0, render=True, config=MODEL_TOWN)
    assert seen
    intents = range(tok.mode_offsets["intent"], tok.mode_offsets["intent"] + 4)
    for ids in seen:
        assert ids[0] == 1 and ids[1] in intents and ids[2] == 2 and set(ids[3:]) == {0}
    bad = CliRunner().invoke(cli, [*args, "--goal-mode", "compass"])
    assert bad.exit_code == 2 and "compass" in bad.output
