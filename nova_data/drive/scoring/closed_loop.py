"""Closed-loop scoring in the synthetic town: SR, SPL, collision rate with bootstrap CIs.

Episodes use scene seeds ``EPISODE_SEED_BASE + i`` (held out from build-shards' town
scenes, which use 0, 1, ...). Metrics per episode (nova_data.drive.env.closed_loop):
success = goal reached within the radius and time limit with no collision and no rule
violation; SPL = S x L_opt / max(L_agent, L_opt); collision = contact with an obstacle or a
traffic-rule violation (off the drivable area, a red light or a stop sign run).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from nova_data.drive.env.closed_loop import ClosedLoopTown
from nova_data.drive.env.protocols import ClosedLoopEnv, Controller
from nova_data.engine import Jobs, map_scenes
from nova_data.town.config import TownConfig

__all__ = [
    "EPISODE_SEED_BASE",
    "MODEL_TOWN",
    "EpisodeResult",
    "bootstrap_ci",
    "run_episodes",
    "score_run",
    "summarize",
]

EPISODE_SEED_BASE = 10_000
# The model's episodes render the camera at 400x225 (the record resizes it to the model's
# input anyway): a quarter of the pixels of the default town camera, the same world.
MODEL_TOWN = TownConfig(image_size=(400, 225))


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
    # For plots and the episode MCAP: the ego (x, y, yaw) in the town's world frame (m,
    # rad) at every control step from the start, the planned route (x, y) and the goal.
    trajectory: tuple[tuple[float, float, float], ...] = ()
    route_xy: tuple[tuple[float, float], ...] = ()
    goal_xy: tuple[float, float] = (0.0, 0.0)
    # What happened and when, in the town's words ("7.20s: ran the red light at stop-4-...",
    # "51.05s: reached the goal"): a rule violation does not end an episode, so the reason
    # alone does not say where a failure happened.
    events: tuple[str, ...] = ()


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
    controller: Controller,
    episodes: int,
    *,
    seed: int = 0,
    config: TownConfig | None = None,
    render: bool = False,
    max_episode_s: float | None = None,
    first_episode: int = 0,
    workers: int = 1,
) -> list[EpisodeResult]:
    """Drive ``controller`` through episodes ``first_episode`` .. ``first_episode +
    episodes - 1`` of the town of ``seed`` (an episode's start, goal and traffic depend
    only on its number, so a later range is a held-out set in the same town).

    ``max_episode_s`` caps each episode's time limit (L_opt / 3 m/s + 60 s otherwise).
    ``workers`` > 1 drives the episodes in that many spawned processes, one thread each
    (:func:`nova_data.engine.map_scenes`); each builds the town and a copy of
    ``controller`` once (a model is reloaded from its run folder), and the results come
    back in episode order, the same as in one process: an episode resets the world and
    the controller, so it does not depend on what ran before it.
    """
    if first_episode < 0:
        raise ValueError(f"first_episode must be >= 0, got {first_episode}")
    setup_args = (controller, seed, config or TownConfig(), render, max_episode_s, first_episode)
    return list(map_scenes(Jobs(_episode_context, setup_args, _drive_episode, episodes), workers))


def _episode_context(controller, seed, config, render, max_episode_s, first_episode):
    """The environment the episodes are driven in: the town (a ClosedLoopEnv)."""
    env = ClosedLoopTown(config, seed, render=render, max_episode_s=max_episode_s)
    return env, controller, first_episode


def _drive_episode(context: tuple[ClosedLoopEnv, Controller, int], index: int) -> EpisodeResult:
    env, controller, first_episode = context
    i = first_episode + index
    obs = env.reset(EPISODE_SEED_BASE + i)
    controller.reset(env)
    path = [_pose(env)]
    while not env.status.done:
        obs, st = env.step(*controller.act(env, obs))
        path.append(_pose(env))
    st = env.status
    return EpisodeResult(
        controller.name,
        i,
        st.success,
        st.spl,
        st.collided or st.violation,
        st.path_length_m,
        st.optimal_length_m,
        st.t_s,
        _reason(st),
        tuple(path),
        tuple((round(float(x), 2), round(float(y), 2)) for x, y in obs.route_world[::5]),
        (round(float(obs.goal_world[0]), 2), round(float(obs.goal_world[1]), 2)),
        _merged_events(st.events, getattr(controller, "events", ())),
    )


def _merged_events(town: list[str], controller) -> tuple[str, ...]:
    """The town's events and the controller's own (a controller may keep ``events``, "T s:
    ..." lines of the current episode, as ModelDriver's red-light hold does), in time order."""
    return tuple(sorted([*town, *controller], key=lambda e: float(e.split("s:", 1)[0])))


def _pose(env: ClosedLoopEnv) -> tuple[float, float, float]:
    x, y, yaw = env.ego_pose()
    return (round(x, 2), round(y, 2), round(yaw, 4))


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


def score_run(
    run,
    episodes: int,
    *,
    seed: int = 0,
    name: str | None = None,
    town: TownConfig = MODEL_TOWN,
    max_episode_s: float | None = None,
    brake_override: bool = False,
    light_hold: bool = False,
    first_episode: int = 0,
    workers: int = 1,
) -> dict:
    """Closed-loop summary of the model of a training run folder (rendered sensors);
    ``brake_override`` drives it with the safety monitor's override on, ``light_hold``
    with the red-light hold (controllers.light_hold_speed); ``workers`` processes drive
    the episodes (:func:`run_episodes`)."""
    from nova_data.drive.scoring.controllers import ModelDriver

    driver = ModelDriver.from_run(run, name, brake_override=brake_override, light_hold=light_hold)
    results = run_episodes(
        driver,
        episodes,
        seed=seed,
        render=True,
        config=town,
        max_episode_s=max_episode_s,
        first_episode=first_episode,
        workers=workers,
    )
    return summarize(results)
