"""Open-loop scoring on any shards: action errors, 1 s / 2 s trajectory L2, predicted-path
collisions against the logged agents and drivable-area compliance, by split and scene."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

from nova_data.dataset import ShardDataset, collate, model_columns, to_tensors
from nova_data.model.safety import _sample, rollout_footprint

__all__ = ["score_open_loop"]


def _rollout_xy(
    action: torch.Tensor, v_max: float, wheelbase: float, horizon_s: float
) -> torch.Tensor:
    """(B, 2) ego-frame position after ``horizon_s`` of the predicted action (bicycle)."""
    steer, speed = action[:, 0], action[:, 1].clamp(0, 1) * v_max
    steps = 20
    x = torch.zeros_like(steer)
    y, yaw = x.clone(), x.clone()
    dt = horizon_s / steps
    for _ in range(steps):
        yaw = yaw + speed * torch.tan(steer) / wheelbase * dt
        x, y = x + speed * torch.cos(yaw) * dt, y + speed * torch.sin(yaw) * dt
    return torch.stack([x, y], 1)


def score_open_loop(policy, root: Path, batch_size: int = 32) -> dict:
    """Metrics over every record of the shards at ``root`` (all splits)."""
    names = ShardDataset(root, transform=None, columns=["record_id"]).shards.contract.names
    ds = ShardDataset(
        root,
        transform=None,
        columns=[*model_columns(names), "scene_id", "split", "speed_mps"],
    )
    cfg = policy.model.cfg
    rows = []
    with torch.no_grad():
        for start in range(0, len(ds), batch_size):
            raw = [ds[i] for i in range(start, min(start + batch_size, len(ds)))]
            batch = collate([to_tensors(r) for r in raw])  # one decode per record
            out = policy.model(batch)
            action = out["action"]
            pts = rollout_footprint(
                action[:, 0], action[:, 1].clamp(0, 1) * cfg.v_max_mps, cfg.wheelbase_m
            )
            hit = (_sample(batch["occupancy"][:, 0], pts, 25.0) > 0.5).any(1)
            on_road = (_sample(batch["map"][:, 0], pts, 25.0) > 0.5).all(1)
            l2 = {}
            for horizon, idx in ((1.0, 1), (2.0, 3)):
                xy = _rollout_xy(action, cfg.v_max_mps, cfg.wheelbase_m, horizon)
                l2[horizon] = (xy - batch["future"][:, idx, :2]).norm(dim=1)
            for k, rec in enumerate(raw):
                speed_pred = float(action[k, 1].clamp(0, 1)) * cfg.v_max_mps
                rows.append(
                    {
                        "split": rec["split"],
                        "scene": rec["scene_id"],
                        "steer_abs_err": abs(float(action[k, 0]) - float(rec["steer_rad"])),
                        "speed_abs_err": abs(speed_pred - float(rec["speed_mps"])),
                        "l2_1s": float(l2[1.0][k]) if rec["future_valid"][1] else None,
                        "l2_2s": float(l2[2.0][k]) if rec["future_valid"][3] else None,
                        "collision_1s": bool(hit[k]),
                        "on_drivable_1s": bool(on_road[k]),
                    }
                )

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
