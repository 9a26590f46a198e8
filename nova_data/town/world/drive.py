"""Record one scene of the world at the simulation rate, then sample it at any time.

:func:`record_drive` runs a :class:`World` for a scene's duration at ``SIM_DT_S`` and
keeps every state; :class:`DriveLog` interpolates the ego pose and every actor's box at
sensor times (cameras at 12 Hz, LiDAR at 20 Hz, CAN at up to 100 Hz) between steps.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.geometry import SE3
from nova_data.town.world.town import ActorBox, World

__all__ = ["SIM_DT_S", "DriveLog", "record_drive"]

SIM_DT_S = 0.05


@dataclass(frozen=True)
class DriveLog:
    """States of one scene at times ``t_s`` (T,) seconds from the scene start.

    ego: (T, 7) x_m, y_m, yaw_rad (unwrapped), speed_mps, steer_rad (road wheel, left +),
    accel_mps2, yaw_rate_rps. actors: (T, A, 5) box centre x, y, yaw (unwrapped), vx, vy.
    ``actor_ids``/``actor_kinds``/``actor_sizes`` (A, 3) describe the A actors.
    """

    t_s: NDArray[np.float64]
    ego: NDArray[np.float64]
    actors: NDArray[np.float64]
    actor_ids: tuple[str, ...]
    actor_kinds: tuple[str, ...]
    actor_sizes: NDArray[np.float64]
    route_xy: NDArray[np.float64]
    route_length_m: float
    wheelbase_m: float
    center_offset_m: float

    def _interp(self, values: NDArray[np.float64], t: float) -> NDArray[np.float64]:
        i = int(np.clip(np.searchsorted(self.t_s, t) - 1, 0, len(self.t_s) - 2))
        w = float(np.clip((t - self.t_s[i]) / (self.t_s[i + 1] - self.t_s[i]), 0.0, 1.0))
        return (1 - w) * values[i] + w * values[i + 1]

    def ego_state(self, t: float) -> NDArray[np.float64]:
        """(7,) interpolated ego state at scene time ``t`` s (see class docstring)."""
        return self._interp(self.ego, t)

    def world_from_ego(self, t: float) -> SE3:
        x, y, yaw = self.ego_state(t)[:3]
        return SE3.from_xy_yaw(float(x), float(y), float(yaw))

    def boxes(self, t: float) -> list[ActorBox]:
        """Every actor's box at ``t`` (parked cars included; ego excluded)."""
        state = self._interp(self.actors, t)
        out = []
        for k, aid in enumerate(self.actor_ids):
            x, y, yaw, vx, vy = state[k]
            size = tuple(float(v) for v in self.actor_sizes[k])
            out.append(
                ActorBox(
                    aid,
                    self.actor_kinds[k],
                    (float(x), float(y), size[2] / 2),
                    size,
                    float(yaw),
                    (float(vx), float(vy)),
                )
            )
        return out


def actor_colour(actor_id: str, kind: str) -> tuple[int, int, int]:
    """A stable colour per actor (crc32 of its id), pedestrians in clothing tones."""
    h = zlib.crc32(actor_id.encode())
    palette = (
        [
            (180, 30, 30),
            (30, 60, 160),
            (220, 220, 225),
            (20, 20, 24),
            (120, 120, 130),
            (200, 160, 40),
            (40, 110, 60),
        ]
        if kind != "pedestrian"
        else [(150, 40, 90), (40, 40, 120), (200, 120, 40), (60, 90, 60)]
    )
    return palette[h % len(palette)]


def record_drive(world: World, duration_s: float) -> DriveLog:
    """Run ``world`` for ``duration_s`` s (plus one step) and keep every state."""
    steps = round(duration_s / SIM_DT_S) + 2
    first = world.actor_boxes()
    ids = tuple(a.actor_id for a in first)
    kinds = tuple(a.kind for a in first)
    sizes = np.array([a.size_lwh for a in first], dtype=np.float64).reshape(-1, 3)
    t = np.zeros(steps)
    ego = np.zeros((steps, 7))
    actors = np.zeros((steps, len(ids), 5))
    for k in range(steps):
        st = world.ego.state
        t[k] = world.t_s
        ego[k] = (
            st.x_m,
            st.y_m,
            st.yaw_rad,
            st.speed_mps,
            st.steer_rad,
            st.accel_mps2,
            st.yaw_rate_rps,
        )
        actors[k] = [(*a.center[:2], a.yaw_rad, *a.velocity) for a in world.actor_boxes()]
        world.step(SIM_DT_S)
    ego[:, 2] = np.unwrap(ego[:, 2])
    if len(ids):
        actors[:, :, 2] = np.unwrap(actors[:, :, 2], axis=0)
    return DriveLog(
        t,
        ego,
        actors,
        ids,
        kinds,
        sizes,
        world.ego.route.points.copy(),
        world.ego.route.length_m,
        world.ego.params.wheelbase_m,
        world.ego.params.center_offset_m,
    )
