"""PDMS and EPDMS of each method's plans over a dataset's records, as NAVSIM's one-stage
scorer computes them (shared/reference/navsim-epdms.md sections 1, 4 and 5).

Per record: the plan and the logged future (the human) are simulated
(:mod:`~nova_data.drive.scoring.navsim.tracking`) and scored
(:mod:`~nova_data.drive.scoring.navsim.metrics`) in the record's scene
(:mod:`~nova_data.drive.scoring.navsim.scene`).

- **EP**: raw progress over the larger of the plan's and the human's progress times their
  multipliers (the human stands in for NAVSIM's PDM-Closed reference: docs/scoring.md
  says why); above 5 m, ``clip(raw / norm, 0, 1)``, else 1.
- **Human filter** (EPDMS): every sub-score the human scores 0 on (simulated and scored
  alone: EP against itself, no past, so HC 1) is 1 for the plan.
- **EC**: against the same method's plan of the record 0.5 s earlier in the episode
  (0.45-0.55 s); without one EC's value and weight are left out (denominator 14).
- ``EPDMS = NC * DAC * DDC * TLC * (5 EP + 5 TTC + 2 LK + 2 HC + 2 EC) / 16``, TLC
  left out of the product where the source records no light (it is reported as not
  available, never as 1); ``PDMS = NC * DAC * (5 TTC + 5 EP + 2 C) / 12`` with v1's
  EP (``raw * multipliers / norm``, and no human filter).

Means over records, overall, by split and by episode, with the count of records scored
and of those left out by reason.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.drive.scoring.navsim.metrics import extended_comfort, score_states
from nova_data.drive.scoring.navsim.scene import NavsimScene
from nova_data.drive.scoring.navsim.tracking import HORIZON_S, TrackerParams, simulate

__all__ = ["MULTIPLIERS", "SUB_SCORES", "WEIGHTS", "score_scenes", "summarize"]

MULTIPLIERS = (
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "traffic_light_compliance",
)
WEIGHTS = {
    "ego_progress": 5.0,
    "time_to_collision_within_bound": 5.0,
    "lane_keeping": 2.0,
    "history_comfort": 2.0,
    "two_frame_extended_comfort": 2.0,
}
SUB_SCORES = (*MULTIPLIERS, *WEIGHTS)
PROGRESS_THRESHOLD_M = 5.0
EC_GAP_S = (0.45, 0.55)


def _multiplier(s: Mapping[str, Any], names: Sequence[str]) -> float:
    return float(np.prod([1.0 if s[k] is None else s[k] for k in names]))


def _ep(raw: float, norm: float) -> float:
    return float(np.clip(raw / norm, 0.0, 1.0)) if norm > PROGRESS_THRESHOLD_M else 1.0


def _simulate_all(scenes: Sequence[NavsimScene], plans: Sequence[NDArray], step_s: float):
    """(B, 41, STATE) states of one plan per scene (scenes grouped by wheelbase)."""
    out = [None] * len(scenes)
    by_wheelbase: dict[float, list[int]] = defaultdict(list)
    for i, sc in enumerate(scenes):
        by_wheelbase[sc.wheelbase_m].append(i)
    for wheelbase, idx in by_wheelbase.items():
        batch = np.stack([np.asarray(plans[i], np.float64)[:, :3] for i in idx])
        initial = np.stack([scenes[i].initial for i in idx])
        states = simulate(batch, step_s, initial, TrackerParams(wheelbase_m=wheelbase))
        for j, i in enumerate(idx):
            out[i] = states[j]
    return out


def _usable(plan: Any, step_s: float) -> NDArray[np.float64] | None:
    """The plan's first 4 s, or None when it stops short of 4 s or is not finite."""
    plan = np.asarray(plan, np.float64)
    n = round(HORIZON_S / step_s)
    if plan.ndim != 2 or plan.shape[0] < n or plan.shape[1] < 3 or not np.isfinite(plan).all():
        return None
    return plan[:n, :3]


def _record_scores(agent: dict, human: dict) -> tuple[dict, float]:
    """One record's sub-scores after the human filter (EP normalised, EC still to come)
    and its PDMS."""
    norm = max(
        agent["progress_m"] * _multiplier(agent, MULTIPLIERS),
        human["progress_m"] * _multiplier(human, MULTIPLIERS),
    )
    human_ep = _ep(human["progress_m"], human["progress_m"] * _multiplier(human, MULTIPLIERS))
    filtered = {k: agent[k] for k in (*MULTIPLIERS, "time_to_collision_within_bound")}
    filtered["lane_keeping"] = agent["lane_keeping"]
    filtered["history_comfort"] = agent["history_comfort"]
    filtered["ego_progress"] = _ep(agent["progress_m"], norm)
    human_view = {**human, "ego_progress": human_ep}
    for k in filtered:
        if human_view.get(k) == 0.0:
            filtered[k] = 1.0
    # PDMS (v1): NC, DAC multiply; EP scaled by the plan's multipliers; no filter.
    v1_mult = _multiplier(agent, MULTIPLIERS[:2])
    v1_norm = max(
        agent["progress_m"] * v1_mult, human["progress_m"] * _multiplier(human, MULTIPLIERS[:2])
    )
    if v1_norm > PROGRESS_THRESHOLD_M:
        v1_ep = agent["progress_m"] * v1_mult / v1_norm
    else:
        v1_ep = 1.0 if v1_mult > 0 else 0.0
    pdms = (
        v1_mult
        * (5 * agent["time_to_collision_within_bound"] + 5 * v1_ep + 2 * agent["comfort"])
        / 12
    )
    return filtered, pdms


def _epdms(s: Mapping[str, Any]) -> float:
    mult = _multiplier(s, MULTIPLIERS)
    weights = {k: w for k, w in WEIGHTS.items() if s.get(k) is not None}
    return mult * sum(w * s[k] for k, w in weights.items()) / sum(weights.values())


def _previous(scenes: Sequence[NavsimScene]) -> list[int | None]:
    """For each scene, the index of its episode's scene 0.45-0.55 s earlier, or None."""
    by_episode: dict[str, list[int]] = defaultdict(list)
    for i, sc in enumerate(scenes):
        by_episode[sc.episode_id].append(i)
    out: list[int | None] = [None] * len(scenes)
    for idx in by_episode.values():
        times = np.array([scenes[i].timestamp_us for i in idx], np.int64)
        for j, i in enumerate(idx):
            gap = (times[j] - times) / 1e6
            ok = np.flatnonzero((gap >= EC_GAP_S[0]) & (gap <= EC_GAP_S[1]))
            if len(ok):
                out[i] = idx[int(ok[np.argmin(np.abs(gap[ok] - 0.5))])]
    return out


def _aggregate(rows: list[dict]) -> dict[str, Any]:
    if not rows:
        return {"records": 0, "epdms": None, "pdms": None}
    out: dict[str, Any] = {"records": len(rows)}
    out["epdms"] = float(np.mean([r["epdms"] for r in rows]))
    out["pdms"] = float(np.mean([r["pdms"] for r in rows]))
    for k in SUB_SCORES:
        vals = [r[k] for r in rows if r.get(k) is not None]
        out[k] = float(np.mean(vals)) if vals else None
        out[f"{k}_records"] = len(vals)
    return out


def score_scenes(
    scenes: Sequence[NavsimScene], methods: Mapping[str, Mapping[str, NDArray]], step_s: float
) -> dict[str, dict[str, Any]]:
    """Per method: its scored rows (one per scene with a usable plan: the filtered
    sub-scores, ``epdms``, ``pdms``, ``split``, ``episode_id``, ``record_id``) and the count
    of scenes without a usable plan. Scenes of whole episodes (EC looks 0.5 s back)."""
    humans = _simulate_all(scenes, [sc.human for sc in scenes], step_s)
    human_scores = [score_states(st, sc, with_past=False) for st, sc in zip(humans, scenes)]
    previous = _previous(scenes)
    out = {}
    for name, plans in methods.items():
        usable = [(i, _usable(plans.get(sc.record_id), step_s)) for i, sc in enumerate(scenes)]
        usable = [(i, p) for i, p in usable if p is not None]
        simulated = _simulate_all([scenes[i] for i, _ in usable], [p for _, p in usable], step_s)
        states = dict(zip([i for i, _ in usable], simulated))
        rows = []
        for i, st in states.items():
            sc = scenes[i]
            filtered, pdms = _record_scores(score_states(st, sc), human_scores[i])
            prev = previous[i]
            filtered["two_frame_extended_comfort"] = (
                None
                if prev is None or prev not in states
                else (1.0 if extended_comfort(st, states[prev], sc.ego) else 0.0)
            )
            rows.append(
                {
                    **filtered,
                    "epdms": _epdms(filtered),
                    "pdms": pdms,
                    "record_id": sc.record_id,
                    "split": sc.split,
                    "episode_id": sc.episode_id,
                }
            )
        out[name] = {"rows": rows, "unplanned": len(scenes) - len(usable)}
    return out


def summarize(
    parts: Sequence[Mapping[str, Mapping[str, Any]]], skipped: Mapping[str, int]
) -> dict[str, dict[str, Any]]:
    """Each method's means over every part's rows (overall, by split, by episode) and the
    records left out: ``skipped`` (no scene) and those without a usable plan."""
    names = list(dict.fromkeys(name for part in parts for name in part))
    out = {}
    for name in names:
        rows = [r for part in parts for r in part.get(name, {}).get("rows", [])]
        unplanned = sum(part.get(name, {}).get("unplanned", 0) for part in parts)
        by_split, by_episode = defaultdict(list), defaultdict(list)
        for r in rows:
            by_split[r["split"]].append(r)
            by_episode[r["episode_id"]].append(r)
        out[name] = {
            "all": _aggregate(rows),
            "by_split": {k: _aggregate(v) for k, v in sorted(by_split.items())},
            "by_episode": {k: _aggregate(v)["epdms"] for k, v in sorted(by_episode.items())},
            "excluded": {**dict(skipped), "records_without_a_4s_plan": unplanned},
        }
    return out
