"""What closed-loop scoring drives: an environment and the controllers that drive in it.

:class:`ClosedLoopEnv` is the environment's side (the town's is
:class:`nova_data.drive.env.closed_loop.ClosedLoopTown`): episodes by number, a step per
control decision, the episode's status, the ego's pose. :class:`Controller` is the
driver's side: ``reset(env)`` at an episode's start, then ``act(env, obs)`` ->
(steer_rad, speed_mps) until the status says the episode is done. Scoring
(nova_data/drive/scoring/closed_loop.py) depends on these two and nothing else of the
town; the town's reference controllers (its expert, constant velocity, the goal-ignoring
lane follower) are in :mod:`nova_data.drive.env.baselines`.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

__all__ = ["ClosedLoopEnv", "Controller"]


@runtime_checkable
class ClosedLoopEnv(Protocol):
    """An environment a controller drives, one ``dt_s`` step per decision."""

    dt_s: float

    @property
    def status(self) -> Any:
        """The episode's status (``done``, ``success``, ``spl``, ``collided``,
        ``violation``, ``path_length_m``, ``optimal_length_m``, ``t_s``, ``events``)."""

    def reset(self, episode: int) -> Any:
        """Start episode ``episode`` (a scene seed); its first observation."""

    def step(self, steer_rad: float, speed_mps: float) -> tuple[Any, Any]:
        """Apply the action for one step: (observation, status)."""

    def ego_pose(self) -> tuple[float, float, float]:
        """The ego's x, y (m, world) and yaw (rad) now."""


@runtime_checkable
class Controller(Protocol):
    """A driver: ``name`` (its row in the tables), ``reset`` and ``act``."""

    name: str

    def reset(self, env: ClosedLoopEnv) -> None:
        """Prepare for the episode ``env`` has just started."""

    def act(self, env: ClosedLoopEnv, obs: Any) -> tuple[float, float]:
        """(steer_rad road-wheel, left +; speed_mps) for the current observation."""
