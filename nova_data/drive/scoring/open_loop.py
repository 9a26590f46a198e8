"""Open-loop scoring on any shards: action errors, 1 s / 2 s trajectory L2, predicted-path
collisions against the logged agents and drivable-area compliance, by split and scene;
and the planning literature's L2 and collision rate at 1 / 2 / 3 s in both of its
conventions (:mod:`nova_data.drive.scoring.planning`, :func:`score_planning`).

Two kinds of prediction are scored the same way: the reference model's actions
(:func:`score_open_loop`) and a vision-language model's text answers, parsed with the
export's conversation template (:func:`score_text_answers`, :mod:`nova_data.export`).
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nova_data.drive.model.config import ModelConfig
from nova_data.drive.model.safety import _sample, rollout_footprint
from nova_data.drive.scoring.planning import (
    PLANNING_COLUMNS,
    held_action_plan,
    logged_collisions,
    planning_records,
    reference_plans,
    score_plans,
    waypoint_plan,
)
from nova_data.errors import ShardError
from nova_data.reading.dataset import ShardDataset, collate, tensor_columns, to_tensors

__all__ = ["score_open_loop", "score_planning", "score_text_answers"]

# A method's plans: record id -> (T, 3) trajectory in the record's ego frame.
Plans = dict[str, np.ndarray]


def _rollout_xy(
    steer: torch.Tensor, speed_mps: torch.Tensor, wheelbase: float, horizon_s: float
) -> torch.Tensor:
    """(B, 2) ego-frame position after ``horizon_s`` of the action held (bicycle model)."""
    steps = 20
    x = torch.zeros_like(steer)
    y, yaw = x.clone(), x.clone()
    dt = horizon_s / steps
    for _ in range(steps):
        yaw = yaw + speed_mps * torch.tan(steer) / wheelbase * dt
        x, y = x + speed_mps * torch.cos(yaw) * dt, y + speed_mps * torch.sin(yaw) * dt
    return torch.stack([x, y], 1)


def _dataset(root: Path) -> ShardDataset:
    names = ShardDataset(root, transform=None, columns=["record_id"]).shards.contract.names
    return ShardDataset(
        root,
        transform=None,
        columns=[*tensor_columns(names), "scene_id", "split", "speed_mps"],
    )


def _batches(ds: ShardDataset, batch_size: int) -> Iterator[list[dict[str, Any]]]:
    for start in range(0, len(ds), batch_size):
        yield [ds[i] for i in range(start, min(start + batch_size, len(ds)))]


def _metric_rows(
    raw: list[dict[str, Any]],
    batch: dict[str, Any],
    steer: torch.Tensor,
    speed_mps: torch.Tensor,
    target: Callable[[dict[str, Any]], tuple[float, float]],
    wheelbase_m: float,
    predicted: list[tuple[float, float]] | None = None,
) -> list[dict[str, Any]]:
    """One row of metrics per record: predicted (B,) float32 steer (rad) and speed (m/s)
    against ``target(record)`` (steer, speed) and the record's future and rasters.
    ``predicted``: the same actions as Python floats, when the tensors round them (text
    answers: the action error of an exact answer is then exactly 0)."""
    pts = rollout_footprint(steer, speed_mps, wheelbase_m)
    hit = (_sample(batch["occupancy"][:, 0], pts, 25.0) > 0.5).any(1)
    on_road = (_sample(batch["map"][:, 0], pts, 25.0) > 0.5).all(1)
    l2 = {}
    for horizon, idx in ((1.0, 1), (2.0, 3)):
        xy = _rollout_xy(steer, speed_mps, wheelbase_m, horizon)
        l2[horizon] = (xy - batch["future"][:, idx, :2]).norm(dim=1)
    rows = []
    for k, rec in enumerate(raw):
        want_steer, want_speed = target(rec)
        got_steer, got_speed = (
            predicted[k] if predicted is not None else (float(steer[k]), float(speed_mps[k]))
        )
        rows.append(
            {
                "split": rec["split"],
                "scene": rec["scene_id"],
                "steer_abs_err": abs(got_steer - want_steer),
                "speed_abs_err": abs(got_speed - want_speed),
                "l2_1s": float(l2[1.0][k]) if rec["future_valid"][1] else None,
                "l2_2s": float(l2[2.0][k]) if rec["future_valid"][3] else None,
                "collision_1s": bool(hit[k]),
                "on_drivable_1s": bool(on_road[k]),
            }
        )
    return rows


def _label(rec: dict[str, Any]) -> tuple[float, float]:
    return float(rec["steer_rad"]), float(rec["speed_mps"])


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    def agg(group: list[dict]) -> dict:
        def mean(key):
            vals = [r[key] for r in group if r[key] is not None]
            return float(np.mean(vals)) if vals else None

        return {
            "records": len(group),
            "steer_mae_rad": mean("steer_abs_err"),
            "speed_mae_mps": mean("speed_abs_err"),
            "l2_1s_m": mean("l2_1s"),
            "l2_2s_m": mean("l2_2s"),
            "collision_rate_1s": mean("collision_1s"),
            "drivable_compliance_1s": mean("on_drivable_1s"),
        }

    by_split, by_scene = defaultdict(list), defaultdict(list)
    for r in rows:
        by_split[r["split"]].append(r)
        by_scene[r["scene"]].append(r)
    return {
        "all": agg(rows),
        "by_split": {k: agg(v) for k, v in sorted(by_split.items())},
        "by_scene": {k: agg(v) for k, v in sorted(by_scene.items())},
    }


def future_step_s(ds: ShardDataset) -> float:
    """The spacing of the records' future steps, s (their record config's)."""
    return ds.shards.manifest.future_step_s


def _add_plans(plans: Plans | None, raw, steer, speed, wheelbase_m: float, step_s: float):
    """Each record's held-action plan (:func:`held_action_plan`) into ``plans``."""
    if plans is None:
        return
    for k, rec in enumerate(raw):
        steps = len(rec["future_valid"])
        plans[rec["record_id"]] = held_action_plan(
            float(steer[k]), float(speed[k]), wheelbase_m, step_s, steps
        )


def score_open_loop(policy, root: Path, batch_size: int = 32, plans: Plans | None = None) -> dict:
    """Metrics of the reference model's actions over every record at ``root`` (all splits);
    ``plans``, when given, receives each record's plan for :func:`score_planning`."""
    ds = _dataset(root)
    cfg = policy.model.cfg
    step_s = future_step_s(ds)
    rows = []
    with torch.no_grad():
        for raw in _batches(ds, batch_size):
            batch = collate([to_tensors(r) for r in raw])  # one decode per record
            action = policy.model(batch)["action"]
            speed = action[:, 1].clamp(0, 1) * cfg.v_max_mps
            rows += _metric_rows(raw, batch, action[:, 0], speed, _label, cfg.wheelbase_m)
            _add_plans(plans, raw, action[:, 0], speed, cfg.wheelbase_m, step_s)
    return _summary(rows)


def score_planning(
    root: Path,
    methods: dict[str, Plans],
    *,
    references: bool = True,
    exclude_logged_collisions: bool = True,
) -> dict[str, dict]:
    """The planning metrics (:func:`nova_data.drive.scoring.planning.score_plans`) of each
    method's plans over the records at ``root``, after the reference rows (the logged
    future and constant velocity) when ``references``; ``exclude_logged_collisions``: as
    score_plans (ST-P3 / UniAD's exclusion, the default)."""
    names = ShardDataset(root, transform=None, columns=["record_id"]).shards.contract.names
    ds = ShardDataset(root, transform=None, columns=[c for c in PLANNING_COLUMNS if c in names])
    records = planning_records([ds[i] for i in range(len(ds))])
    step_s = future_step_s(ds)
    every = dict(reference_plans(records, step_s)) if references else {}
    every.update(methods)
    logged = logged_collisions(records, step_s)
    return {
        name: score_plans(
            records,
            plans,
            step_s,
            exclude_logged_collisions=exclude_logged_collisions,
            logged=logged,
        )
        for name, plans in every.items()
    }


def score_rater_feedback(root: Path, methods: dict[str, Plans]) -> dict[str, dict] | None:
    """WOD-E2E's RFS and ADE (:mod:`nova_data.drive.scoring.rater_feedback`) of each
    method's plans and the reference rows over the rated records at ``root``; None when
    the shards hold no rated record (contract v4's rated_xy)."""
    from nova_data.drive.scoring.rater_feedback import RFS_COLUMNS, score_rfs

    names = ShardDataset(root, transform=None, columns=["record_id"]).shards.contract.names
    if "rated_xy" not in names:
        return None
    ds = ShardDataset(root, transform=None, columns=list(RFS_COLUMNS))
    rows = [ds[i] for i in range(len(ds))]
    if not any(r["rated_xy"] is not None for r in rows):
        return None
    return score_rfs(rows, methods, future_step_s(ds))


def _read_answers(path: Path) -> tuple[dict[str, Any], dict[str, int], list[str]]:
    """id -> answer text of a JSON-lines file of ``{"id": ..., "answer": ...}``; counts of
    lines that are not such objects and of repeated ids (the first answer counts), and
    the first few problems, by line number."""
    answers: dict[str, Any] = {}
    counts = {"lines": 0, "malformed_lines": 0, "duplicate_ids": 0}
    problems: list[str] = []
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ShardError(f"{path}: cannot read the predictions ({exc})") from None
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        counts["lines"] += 1
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            obj = None
        if not isinstance(obj, dict) or not isinstance(obj.get("id"), str) or "answer" not in obj:
            counts["malformed_lines"] += 1
            if len(problems) < 5:
                problems.append(f'line {number}: not an object with "id" and "answer"')
            continue
        if obj["id"] in answers:
            counts["duplicate_ids"] += 1
            if len(problems) < 5:
                problems.append(f"line {number}: {obj['id']!r} answered again (ignored)")
            continue
        answers[obj["id"]] = obj["answer"]
    return answers, counts, problems


def score_text_answers(
    root: Path,
    predictions: Path,
    template: Path | None = None,
    batch_size: int = 64,
    plans: Plans | None = None,
) -> dict:
    """Metrics of text answers (``predictions``: JSON lines ``{"id": record_id, "answer":
    text}``) over the records at ``root`` they answer, parsed with the conversation
    ``template`` (default: the built-in one). Action errors are against the action as an
    export states it (the label at the template's printed precision); the rollout
    metrics use the reference model's wheelbase. ``answers`` counts every record without
    an answer, every answer that does not parse and every id the dataset does not have.
    ``plans``, when given, receives each parsed answer's plan: its waypoints when it
    states them (:func:`nova_data.drive.scoring.planning.waypoint_plan`), else its action
    held."""
    from nova_data.export.conversation import load_template, read_answer, stated_action

    tmpl = load_template(template)
    answers, counts, problems = _read_answers(predictions)
    ds = _dataset(root)
    wheelbase = ModelConfig().wheelbase_m
    step_s = future_step_s(ds)
    rows, seen, unparseable = [], set(), 0
    for raw in _batches(ds, batch_size):
        kept, steer, speed, routes = [], [], [], []
        for rec in raw:
            rid = rec["record_id"]
            if rid not in answers:
                continue
            seen.add(rid)
            parsed, why = read_answer(tmpl, answers[rid])
            if parsed is None:
                unparseable += 1
                if len(problems) < 10:
                    problems.append(f"{rid}: the answer does not parse ({why})")
                continue
            kept.append(rec)
            steer.append(parsed.steer_rad)
            speed.append(parsed.speed_mps)
            routes.append(parsed.waypoints)
        if not kept:
            continue
        batch = collate([to_tensors(r) for r in kept])
        target = lambda rec: stated_action(tmpl, rec)  # noqa: E731
        rows += _metric_rows(
            kept,
            batch,
            torch.tensor(steer, dtype=torch.float32),
            torch.tensor(speed, dtype=torch.float32),
            target,
            wheelbase,
            list(zip(steer, speed)),
        )
        _add_plans(plans, kept, steer, speed, wheelbase, step_s)
        if plans is not None:  # an answer that states waypoints is planned by them
            for rec, points in zip(kept, routes):
                if points:
                    plans[rec["record_id"]] = waypoint_plan(points)
    answered = len(seen)
    result = _summary(rows)
    result["answers"] = {
        "records": len(ds),
        "answered": answered,
        "parsed": answered - unparseable,
        "unparseable": unparseable,
        "unparseable_share": unparseable / answered if answered else None,
        "missing": len(ds) - answered,
        "unknown_ids": len(set(answers) - seen),
        **counts,
        "problems": problems,
        "template": tmpl.source,
    }
    return result
