"""Scoring: metric definitions, baselines, determinism, reports and open-loop metrics."""

from __future__ import annotations

import json

import pytest
import torch
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data import ShardDataset
from nova_data.drive.env.baselines import ConstantVelocity, Expert
from nova_data.drive.env.closed_loop import EpisodeStatus
from nova_data.drive.scoring.closed_loop import EpisodeResult, bootstrap_ci, run_episodes, summarize
from nova_data.drive.scoring.report import compare_sr, table_markdown, write_report


def test_spl_of_a_detour_and_failures():
    detour = EpisodeStatus(
        optimal_length_m=100.0, time_limit_s=100.0, t_s=50.0, path_length_m=125.0, reached_goal=True
    )
    assert detour.success and detour.spl == pytest.approx(0.8)
    crash = EpisodeStatus(
        100.0, 100.0, t_s=20.0, path_length_m=100.0, reached_goal=True, collided_with="car-1"
    )
    assert not crash.success and crash.spl == 0.0
    red = EpisodeStatus(
        100.0, 100.0, t_s=20.0, path_length_m=100.0, reached_goal=True, ran_red_light=True
    )
    assert red.violation and not red.success
    late = EpisodeStatus(100.0, 100.0, t_s=120.0, path_length_m=100.0, reached_goal=True)
    assert not late.success


def test_summary_counts_violations_as_collisions_with_intervals():
    results = [
        EpisodeResult("m", 0, True, 1.0, False, 100, 100, 30, "success"),
        EpisodeResult(
            "m",
            1,
            False,
            0.0,
            True,
            20,
            100,
            51.04,
            "ran a red light",
            events=("7.20s: ran the red light at stop-4-a", "51.04s: reached the goal"),
        ),
    ]
    s = summarize(results)
    assert s["SR"] == 0.5 and s["collision"] == 0.5 and s["SPL"] == 0.5
    lo, hi = s["SR_ci"]
    assert 0.0 <= lo <= 0.5 <= hi <= 1.0
    assert bootstrap_ci([1, 1, 1]) == (1.0, 1.0)
    md = table_markdown([s])
    assert "| m | 2 | 50%" in md
    # The failure line says where the violation happened: it did not end the episode.
    assert (
        "episode 1: ran a red light (7.20s: ran the red light at stop-4-a; "
        "51.04s: reached the goal; ended at 51.04 s)" in md
    )


def test_a_model_row_is_compared_with_the_goal_ignoring_row_episode_by_episode(tmp_path):
    def row(method: str, wins: list[bool]) -> dict:
        results = [
            EpisodeResult(method, i, w, 1.0 if w else 0.0, not w, 100, 100, 30, "x")
            for i, w in enumerate(wins)
        ]
        return summarize(results)

    lane = row("lane-following (no goal)", [True, False, False, False] * 5)
    model = row("NovaDrive (model)", [True, True, True, False] * 5)
    close = row("close", [True, True, False, False] * 5)
    rows = [lane, model, close]
    comparisons = compare_sr(rows, ["NovaDrive (model)", "close"], against=lane["method"])
    assert [c["delta"] for c in comparisons] == pytest.approx([0.5, 0.25])
    assert comparisons[0]["significant"] and comparisons[0]["ci"][0] > 0
    md = write_report(rows, tmp_path, comparisons)
    assert "NovaDrive (model) against lane-following (no goal)" in md
    assert "delta SR +50 pt" in md and "p = 0.00): significant" in md
    assert "p = 0.06): not significant at 5 %" in md  # 5 wins, 0 losses: p = 2 / 32
    saved = json.loads((tmp_path / "table1.json").read_text())
    assert saved[1]["paired_SR"]["against"] == "lane-following (no goal)"
    assert "paired_SR" not in saved[0]
    # One episode each cannot tell them apart; without the reference row there is nothing.
    one = compare_sr([row("a", [True]), row("b", [False])], ["a"], against="b")
    assert one[0]["delta"] == 1.0 and one[0]["ci"] == (1.0, 1.0) and one[0]["p_value"] == 1.0
    assert not one[0]["significant"]
    assert compare_sr([model], ["NovaDrive (model)"], against="lane-following (no goal)") == []


@pytest.mark.slow
def test_expert_beats_driving_straight_and_is_deterministic():
    expert = run_episodes(Expert(), 1)
    assert expert[0].success and expert[0].spl > 0.98 and not expert[0].collision
    assert run_episodes(Expert(), 1) == expert
    straight = run_episodes(ConstantVelocity(), 1)
    assert not straight[0].success and straight[0].collision


def test_a_later_episode_range_drives_the_same_episodes():
    # Episode k is the same start, goal and traffic whichever range it is scored in, so
    # --first-episode gives a held-out set in the same town.
    both = run_episodes(ConstantVelocity(), 2)
    later = run_episodes(ConstantVelocity(), 1, first_episode=1)
    assert [r.episode for r in both] == [0, 1] and later[0].episode == 1
    assert later == both[1:] and later[0].trajectory != both[0].trajectory
    with pytest.raises(ValueError, match="first_episode"):
        run_episodes(ConstantVelocity(), 1, first_episode=-1)


@pytest.mark.slow
def test_worker_processes_drive_the_same_episodes_as_one_process():
    one = run_episodes(ConstantVelocity(), 3, first_episode=2)
    two = run_episodes(ConstantVelocity(), 3, first_episode=2, workers=2)
    assert [r.episode for r in two] == [2, 3, 4]
    assert two == one


@pytest.mark.slow
def test_score_cli_writes_table1_and_open_loop(built_dataset, tmp_path):
    run = tmp_path / "run"
    result = CliRunner().invoke(
        cli,
        [
            "train",
            "--data",
            str(built_dataset),
            "--out",
            str(run),
            "--steps",
            "2",
            "--batch-size",
            "4",
        ],
    )
    assert result.exit_code == 0, result.output
    out = tmp_path / "score"
    result = CliRunner().invoke(
        cli, ["score", "--checkpoint", str(run), "--data", str(built_dataset), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "open_loop.json").read_text())
    assert metrics["all"]["records"] == 21 and metrics["all"]["l2_1s_m"] >= 0
    assert set(metrics["by_split"]) == {"train"} and len(metrics["by_scene"]) == 3
    result = CliRunner().invoke(cli, ["score", "--town", "--episodes", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = json.loads((out / "table1.json").read_text())
    assert [r["method"] for r in rows] == [
        "expert",
        "constant-velocity",
        "lane-following (no goal)",
    ]
    assert rows[0]["SR"] == 1.0 and rows[1]["SR"] == 0.0
    # The model in closed loop, plain and with the safety monitor's brake override.
    args = ["score", "--checkpoint", str(run), "--town", "--episodes", "1", "--no-baselines"]
    args += ["--first-episode", "1"]
    result = CliRunner().invoke(
        cli, [*args, "--safety-override", "--max-episode-s", "2", "--no-plots", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    rows = json.loads((out / "table1.json").read_text())
    assert [r["method"] for r in rows] == [
        "NovaDrive (model)",
        "NovaDrive (model) + safety override",
    ]
    assert all(r["episodes_detail"][0]["time_s"] <= 2.0 + 0.1 + 1e-6 for r in rows)
    assert all(r["episodes_detail"][0]["episode"] == 1 for r in rows)
    # Several checkpoints in the same episodes: one row each, named by its folder.
    import shutil

    second = tmp_path / "second"
    shutil.copytree(run, second)
    args = ["score", "--checkpoint", str(run), "--checkpoint", str(second), "--town"]
    args += ["--episodes", "1", "--no-baselines", "--max-episode-s", "2", "--no-plots"]
    result = CliRunner().invoke(cli, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = json.loads((out / "table1.json").read_text())
    assert [r["method"] for r in rows] == ["model (run)", "model (second)"]
    drives = [
        [{k: v for k, v in e.items() if k != "method"} for e in r["episodes_detail"]] for r in rows
    ]
    assert drives[0] == drives[1]  # the same weights drive the same episode alike
    same = CliRunner().invoke(cli, ["score", "--checkpoint", str(run), "--checkpoint", str(run)])
    assert same.exit_code == 2 and "repeat" in same.output
    both = CliRunner().invoke(cli, ["score", "--town", "--data", str(built_dataset)])
    assert both.exit_code == 2 and "give one" in both.output
    # Two worker processes load the model from the run folder and drive the same episodes.
    args = ["score", "--checkpoint", str(run), "--town", "--episodes", "2", "--no-baselines"]
    args += ["--max-episode-s", "2", "--no-plots"]
    details = []
    for workers in ("1", "2"):
        result = CliRunner().invoke(cli, [*args, "--workers", workers, "--out", str(out)])
        assert result.exit_code == 0, result.output
        details.append(json.loads((out / "table1.json").read_text())[0]["episodes_detail"])
    assert [e["episode"] for e in details[1]] == [0, 1]
    assert details[1] == details[0]
    # With the reference rows, the model row is paired with the goal-ignoring one.
    args = ["score", "--checkpoint", str(run), "--town", "--episodes", "1", "--no-plots"]
    result = CliRunner().invoke(cli, [*args, "--max-episode-s", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "NovaDrive (model) against lane-following (no goal)" in result.output
    rows = json.loads((out / "table1.json").read_text())
    assert rows[-1]["paired_SR"]["against"] == "lane-following (no goal)"


def test_brake_override_stops_a_flagged_action(built_dataset, tmp_path):
    from nova_data.drive.model.inference import Policy

    run = tmp_path / "run"
    args = ["train", "--data", str(built_dataset), "--out", str(run), "--steps", "1"]
    assert CliRunner().invoke(cli, [*args, "--batch-size", "4"]).exit_code == 0
    sample = ShardDataset(built_dataset)[0]
    sample["occupancy"] = torch.ones_like(sample["occupancy"])  # every cell occupied
    plain = Policy.load(run).predict(sample)[0]
    braked = Policy.load(run, brake_override=True).predict(sample)[0]
    assert plain["unsafe"] and braked["unsafe"] and braked["speed_mps"] == 0.0
    assert braked["steer_rad"] == plain["steer_rad"]  # the override brakes, it does not steer


def test_paired_delta_and_table2():
    from nova_data.drive.scoring.report import paired_delta, table2_markdown, table2_rows

    same = paired_delta([1, 0, 1, 1], [1, 0, 1, 1])
    assert same["delta"] == 0.0 and same["ci"] == (0.0, 0.0) and not same["significant"]
    better = paired_delta([1] * 20, [0] * 20)
    assert better["delta"] == 1.0 and better["significant"]
    noisy = paired_delta([1, 0, 1, 0], [0, 1, 0, 1])  # as many wins as losses
    assert noisy["delta"] == 0.0 and noisy["ci"][0] < 0 < noisy["ci"][1]
    with pytest.raises(ValueError):
        paired_delta([1, 0], [1])
    from nova_data.drive.scoring.report import sign_test

    assert sign_test(0, 0) == 1.0 and sign_test(3, 0) == 0.25 and sign_test(6, 0) == 0.03125
    assert sign_test(2, 8) == sign_test(8, 2) == pytest.approx(2 * 56 / 1024)

    def row(name, successes):
        results = [
            EpisodeResult(name, i, bool(s), float(s), False, 100, 100, 30, "x")
            for i, s in enumerate(successes)
        ]
        return {**summarize(results), "ablation": name}

    rows = table2_rows([row("full", [1, 1, 1, 1, 1, 1]), row("no-goal-tokens", [0] * 6)])
    md = table2_markdown(rows)
    assert "| full | 6 | 100%" in md and "+0 pt" in md
    assert "| no-goal-tokens | 6 | 0%" in md and "-100 pt" in md and md.rstrip().endswith("yes |")


@pytest.mark.slow
def test_ablate_trains_and_scores_each_variant_with_plots_and_mcap(built_dataset, tmp_path):
    from mcap.reader import make_reader

    from nova_data.drive.scoring.episode_mcap import write_episode_mcap

    out = tmp_path / "abl"
    args = ["ablate", "--data", str(built_dataset), "--out", str(out)]
    args += ["--variants", "no-goal-tokens,full", "--steps", "2", "--episodes", "1"]
    result = CliRunner().invoke(cli, [*args, "--max-episode-s", "4"])
    assert result.exit_code == 0, result.output
    assert "| no-goal-tokens | 1 |" in result.output
    rows = json.loads((out / "table2.json").read_text())
    assert [r["ablation"] for r in rows] == ["full", "no-goal-tokens"]  # reference first
    for r in rows:
        assert (out / r["ablation"] / "checkpoint.pt").is_file()
        e = r["episodes_detail"][0]
        assert e["time_s"] <= 4.0 + 0.1 + 1e-6 and len(e["trajectory"]) >= 2 and e["route_xy"]
        assert set(r["delta_SR"]) == {"delta", "ci", "p_value", "significant"}
    # ablate writes score's figures for its variants: SPL histogram, paths over the map.
    import cv2

    assert cv2.imread(str(out / "spl_hist.png")).shape[:2] == (360, 720)
    assert cv2.imread(str(out / "episodes.png")).shape[1] == 420  # one 420 px panel
    count = write_episode_mcap(rows, tmp_path / "ep.mcap")
    with open(tmp_path / "ep.mcap", "rb") as fh:
        reader = make_reader(fh)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        n = sum(1 for _ in reader.iter_messages())
    assert {"/tf", "/route", "/outcome", "/full/path", "/no-goal-tokens/path"} <= topics
    assert n == count
