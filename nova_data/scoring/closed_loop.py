"""Closed-loop scoring in the synthetic town: SR, SPL, collision rate with bootstrap CIs.

Episodes use scene seeds ``EPISODE_SEED_BASE + i`` (held out from build-shards' town
scenes, which use 0, 1, ...). Metrics per episode (nova_data.town.closed_loop):
success = goal reached within the radius and time limit with no collision and no rule
violation; SPL = S x L_opt / max(L_agent, L_opt); collision = contact with an obstacle or a
traffic-rule violation (off the drivable area, a red light or a stop sign run).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nova_data.town.closed_loop import ClosedLoopTown
from nova_data.town.config import TownConfig

__all__ = ["EPISODE_SEED_BASE", "EpisodeResult", "bootstrap_ci", "run_episodes", "summarize"]

EPISODE_SEED_BASE = 10_000


@dataclass(frozen=True)
class EpisodeResult:
    method: str
    episode: int
    success: bool
    spl: float
    collision: bool
    path_length_m: float
    optimal_length_m: float
    time_s: float
    reason: str


def _reason(st) -> str:
    if st.success:
        return "success"
    if st.collided:
        return f"collision with {st.collided_with}"
    if st.off_road:
        return "left the drivable area"
    if st.ran_red_light:
        return "ran a red light"
    if st.ran_stop_sign:
        return "ran a stop sign"
    if st.reached_goal:
        return "reached the goal after the time limit"
    return "time limit"


def run_episodes(
    controller,
    episodes: int,
    *,
    seed: int = 0,
    config: TownConfig | None = None,
    render: bool = False,
) -> list[EpisodeResult]:
    """Drive ``controller`` through ``episodes`` episodes of the town of ``seed``."""
    env = ClosedLoopTown(config or TownConfig(), seed, render=render)
    out = []
    for i in range(episodes):
        obs = env.reset(EPISODE_SEED_BASE + i)
        controller.reset(env)
        while not env.status.done:
            obs, st = env.step(*controller.act(env, obs))
        st = env.status
        violation = st.collided or st.violation
        out.append(
            EpisodeResult(
                controller.name,
                i,
                st.success,
                st.spl,
                violation,
                st.path_length_m,
                st.optimal_length_m,
                st.t_s,
                _reason(st),
            )
        )
    return out


def bootstrap_ci(values, n: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of the mean over resampled episodes."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, len(v), (n, len(v)))].mean(1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def summarize(results: list[EpisodeResult]) -> dict:
    sr = [r.success for r in results]
    spl = [r.spl for r in results]
    col = [r.collision for r in results]
    return {
        "method": results[0].method,
        "episodes": len(results),
        "SR": float(np.mean(sr)),
        "SR_ci": bootstrap_ci(sr),
        "SPL": float(np.mean(spl)),
        "SPL_ci": bootstrap_ci(spl),
        "collision": float(np.mean(col)),
        "collision_ci": bootstrap_ci(col),
        "episodes_detail": [asdict(r) for r in results],
    }
