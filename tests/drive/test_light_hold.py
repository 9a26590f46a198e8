"""The red-light hold of `nova-data score --light-hold` (scoring/controllers.py)."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.drive.scoring.closed_loop import MODEL_TOWN, run_episodes
from nova_data.drive.scoring.controllers import (
    HOLD_BELOW_MPS,
    ModelDriver,
    holds_at_light,
    light_hold_speed,
)
from nova_data.errors import ConfigError

RED = {"none": 0.05, "green": 0.05, "yellow": 0.1, "red": 0.8}
GREEN = {"none": 0.05, "green": 0.85, "yellow": 0.05, "red": 0.05}


def test_the_hold_stops_a_slow_ego_at_red_or_yellow_only():
    slow, fast = HOLD_BELOW_MPS - 0.05, HOLD_BELOW_MPS + 0.05
    assert light_hold_speed(0.2, slow, RED) == 0.0  # the creep over the line
    assert light_hold_speed(0.2, fast, RED) == 0.2  # braking at speed is the model's own
    assert light_hold_speed(1.5, slow, GREEN) == 1.5  # pulling away at green
    # Red and yellow together decide: neither alone is above even odds here.
    split = {"none": 0.3, "green": 0.0, "yellow": 0.3, "red": 0.4}
    assert light_hold_speed(0.2, slow, split) == 0.0
    assert light_hold_speed(0.2, slow, {**split, "none": 0.6, "yellow": 0.0}) == 0.2
    # The on/off state the episode log reports is the same rule, whatever the command.
    assert holds_at_light(slow, RED) and holds_at_light(slow, split)
    assert not holds_at_light(fast, RED) and not holds_at_light(slow, GREEN)


@pytest.fixture(scope="module")
def light_run(town_shards, tmp_path_factory):
    run = tmp_path_factory.mktemp("hold") / "run"
    args = ["train", "--data", str(town_shards), "--out", str(run), "--steps", "2"]
    result = CliRunner().invoke(cli, [*args, "--batch-size", "4", "--light-loss", "0.5"])
    assert result.exit_code == 0, result.output
    return run


def _drive(driver: ModelDriver):
    """One 2 s episode with rendered sensors, as `score` drives a model."""
    (result,) = run_episodes(driver, 1, max_episode_s=2.0, render=True, config=MODEL_TOWN)
    return result


def _seeing(driver: ModelDriver, probs: dict, speed_mps: float) -> ModelDriver:
    """``driver`` with its policy's reading replaced: it always commands ``speed_mps``
    straight ahead and its light head always gives ``probs``."""
    row = {"steer_rad": 0.0, "speed_mps": speed_mps, "light_probs": probs}
    driver.policy.predict = lambda sample: [dict(row)]
    return driver


def test_a_held_model_stands_at_red_and_the_episode_log_says_when(light_run):
    # Below the hold's speed at red the creep is held at 0 from the first step on.
    held = _seeing(ModelDriver.from_run(light_run, light_hold=True), RED, 0.5)
    assert held.name == "NovaDrive (model) + red-light hold"
    result = _drive(held)
    assert result.path_length_m < 0.05 and held.hold_steps > 0
    assert any("red-light hold on (light head: red 0.80, yellow 0.10)" in e for e in result.events)
    times = [float(e.split("s:")[0]) for e in result.events]
    assert times == sorted(times)
    # The same commands at green, or without the hold, drive on.
    for driver in (
        _seeing(ModelDriver.from_run(light_run, light_hold=True), GREEN, 0.5),
        _seeing(ModelDriver.from_run(light_run), RED, 0.5),
    ):
        moved = _drive(driver)
        assert moved.path_length_m > 0.5 and driver.hold_steps == 0
        assert not any("hold" in e for e in moved.events)


def test_the_hold_needs_a_light_head_and_scores_as_its_own_row(built_dataset, light_run, tmp_path):
    plain = tmp_path / "plain"
    args = ["train", "--data", str(built_dataset), "--out", str(plain), "--steps", "1"]
    assert CliRunner().invoke(cli, [*args, "--batch-size", "4"]).exit_code == 0
    with pytest.raises(ConfigError, match="--light-loss"):
        ModelDriver.from_run(plain, light_hold=True)
    out = tmp_path / "score"
    args = ["score", "--checkpoint", str(light_run), "--town", "--episodes", "1"]
    args += ["--no-baselines", "--no-plots", "--max-episode-s", "1", "--light-hold"]
    result = CliRunner().invoke(cli, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = json.loads((out / "table1.json").read_text())
    assert [r["method"] for r in rows] == [
        "NovaDrive (model)",
        "NovaDrive (model) + red-light hold",
    ]
    result = CliRunner().invoke(cli, ["score", "--town", "--light-hold", "--out", str(out)])
    assert result.exit_code != 0 and "--light-hold needs --checkpoint" in result.output
