"""The synthetic town as a build-shards source: its nuScenes export, read as any nuScenes
dataroot is, plus what only the town knows and no real log records.

That is the state of the traffic light each key frame drives towards (``light_ahead``,
town/signals.LightsAhead at the frame's scene time): the town's lights run on a fixed
schedule, so the town rebuilt from the build's options (town/config.build_town_config)
gives every frame's light exactly. Training reads it from the records (the model's light
head) instead of rebuilding the town.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Any

from nova_data.log_objects import Frame, Scene
from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.town.export.nuscenes_export import scene_time_s
from nova_data.town.signals import LightsAhead

__all__ = ["TownSource", "town_lights"]


def town_lights(
    grid: tuple[int, int], duration_s: float, drift_m: float, three_way: str, seed: int
) -> LightsAhead:
    """The LightsAhead of the town build-shards synthesises with these options."""
    from nova_data.town.config import build_town_config
    from nova_data.town.world.town import Town

    config = build_town_config(tuple(grid), float(duration_s), float(drift_m), three_way)
    return LightsAhead(Town.generate(config, int(seed)).network)


class TownSource:
    """``inner`` (the town's export as a NuScenesSource) with each frame's light ahead
    from ``lights()`` (the same town's LightsAhead, made when a scene is first loaded: a
    process that only lists scenes does not generate the town)."""

    def __init__(self, inner: NuScenesSource, lights: Callable[[], LightsAhead]) -> None:
        self.inner, self._make_lights = inner, lights
        self._lights: LightsAhead | None = None

    @property
    def index_stamps(self) -> dict[str, list[int]]:
        return self.inner.index_stamps

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        return self.inner.scene_names(select)

    def log_of(self, name: str) -> dict[str, Any]:
        return self.inner.log_of(name)

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        scene = self.inner.load(name, with_map=with_map, sweeps=sweeps)
        return replace(scene, frames=tuple(self._with_light(f) for f in scene.frames))

    def _with_light(self, frame: Frame) -> Frame:
        if self._lights is None:
            self._lights = self._make_lights()
        pose = frame.ego_pose.world_from_ego
        ahead = self._lights(
            float(pose.translation[0]),
            float(pose.translation[1]),
            pose.yaw_rad,
            scene_time_s(frame.timestamp_us),
        )
        return replace(frame, light_ahead="none" if ahead is None else ahead[0].lower())
