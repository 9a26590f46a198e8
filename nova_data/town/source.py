"""The synthetic town as a registered build-shards source (``--source town``, the default
without ``--root``).

The driver synthesises the town's drives once, in the nuScenes layout, under
``<out>/_source/<name>`` (beside a remote output: in the user's cache), named by every
option that shapes them, so a build with other options synthesises anew and a rerun
reuses them. Every process then reads that export as any nuScenes dataroot is read, with
what only the town knows and no nuScenes table holds, from the export's ``town.json``
(:mod:`nova_data.town.export.town_extras`): the ego's box and the state of the light each
key frame drives towards (``light_ahead``). Reading needs no simulator: no worker
generates the town.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, like
from nova_data.errors import ConfigError
from nova_data.log_objects import Frame, Scene
from nova_data.sources.nuscenes.spec import NuScenesOptions, open_nuscenes
from nova_data.sources.protocol import Source, SourceRequest, SourceSpec
from nova_data.storage.cache_dir import cache_root
from nova_data.town.config import DRIVE_REVISION, TownConfig, build_town_config
from nova_data.town.export.synth import SynthConfig
from nova_data.town.export.town_extras import TownExtras, read_town_extras

__all__ = ["SPEC", "TownSource", "TownSourceOptions", "town_folder_name"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TownSourceOptions:
    """The town source's own settings (build-shards' options with ``--source town``):
    what the driver synthesises. Those that are TownConfig settings are declared there."""

    scenes: int = like(
        SynthConfig, "scenes", help="Scenes to drive.", cli=CliForm(flag="--town-scenes")
    )
    seed: int = like(SynthConfig, "seed", help="Town and traffic seed.")
    # 2 s at least: a scene then has 4 key frames at 2 Hz.
    duration_s: float = like(
        TownConfig,
        "scene_duration_s",
        help="Seconds per scene.",
        low=2.0,
        cli=CliForm(flag="--town-duration"),
    )
    drift_m: float = like(
        TownConfig,
        "ego_drift_m",
        help="Largest sideways push of the ego, m (recovery data; 0 = none).",
        cli=CliForm(flag="--town-drift"),
    )
    grid: tuple[int, int] = like(
        TownConfig,
        "grid",
        help="Junctions along x and y (4-way ones get traffic lights, 3-way ones stop "
        "signs); traffic scales with the road count.",
        cli=CliForm(flag="--town-grid"),
    )
    three_way: str = like(
        TownConfig,
        "three_way_control",
        help="What controls 3-way junctions (traffic-light: most routes then meet a light).",
        cli=CliForm(flag="--town-three-way", hyphens=True),
    )

    def __post_init__(self) -> None:
        check_declared(self, "town.")

    @property
    def version(self) -> str:
        """The export's version folder: v1.0-mini up to 10 scenes, v1.0-trainval above."""
        from nova_data.town.export.nuscenes_export import town_version

        return town_version(self.scenes)

    def town_config(self, *, sweep_files: bool, cameras: str) -> TownConfig:
        """The TownConfig these options synthesise (:func:`build_town_config`)."""
        return build_town_config(
            self.grid,
            self.duration_s,
            self.drift_m,
            self.three_way,
            sweep_files=sweep_files,
            cameras=cameras,
        )


def town_folder_name(options: TownSourceOptions, *, sweeps: int, camera: str) -> str:
    """The export's folder: everything that shapes the drives is in its name (the drive
    revision too), so a build with other options, or by a version whose drivers behave
    otherwise, synthesises anew instead of reusing stale drives."""
    o = options
    name = f"town-r{DRIVE_REVISION}-seed{o.seed}-{o.scenes}x{o.duration_s:g}s"
    if o.drift_m:
        name += f"-drift{o.drift_m:g}m"
    if tuple(o.grid) != (3, 3):
        name += f"-grid{o.grid[0]}x{o.grid[1]}"
    if o.three_way != "stop_sign":
        name += "-lights3way"
    if sweeps == 0:  # a build that accumulates no sweeps reads only the key frames' files
        name += "-keyframes"
    if camera != "CAM_FRONT":  # another camera than CAM_FRONT needs the town's six
        name += "-cams6"
    return name


def _prepare(request: SourceRequest) -> Path:
    """Synthesise the town's drives (unless an earlier build did) and return their root.

    The town is read by every worker from a local path: beside a remote output it lives in
    the user's cache (on a cluster, synthesise it on shared storage with ``nova-data
    synth`` and read it with ``--source nuscenes --root``)."""
    from nova_data.town.export.nuscenes_export import export_nuscenes

    options: TownSourceOptions = request.options
    camera = request.camera or "CAM_FRONT"
    name = town_folder_name(options, sweeps=request.sweeps, camera=camera)
    base = request.output / "_source" if request.output is not None else cache_root()
    root = base / name
    if not (root / options.version).is_dir():
        town = options.town_config(
            sweep_files=request.sweeps > 0, cameras="front" if camera == "CAM_FRONT" else "all"
        )
        log.info("synthesising %d town scenes into %s", options.scenes, root)
        export_nuscenes(
            root,
            town,
            options.seed,
            options.scenes,
            version=options.version,
            workers=request.workers,
        )
    return root


class TownSource:
    """The town's export read as nuScenes (``inner``) with each frame's ``light_ahead``
    from the export's :class:`TownExtras`."""

    def __init__(self, inner: Source, extras: TownExtras) -> None:
        self.inner, self.extras = inner, extras
        self.dataset, self.version = inner.dataset, inner.version

    def handoff(self) -> Any:
        return self.inner.handoff()

    def scene_names(self, select: Iterable[str] | str | None = None) -> list[str]:
        return self.inner.scene_names(select)

    def log_of(self, name: str) -> dict[str, Any]:
        return self.inner.log_of(name)

    def official_split(self, name: str) -> tuple[str, str] | None:
        return self.inner.official_split(name)

    def source_files(self, name: str) -> list[Path]:
        return [*self.inner.source_files(name), Path(self.extras.where)]

    def load(self, name: str, *, with_map: bool = True, sweeps: int = 0) -> Scene:
        scene = self.inner.load(name, with_map=with_map, sweeps=sweeps)
        return replace(scene, frames=tuple(self._with_light(f) for f in scene.frames))

    def _with_light(self, frame: Frame) -> Frame:
        return replace(frame, light_ahead=self.extras.light_ahead_of(frame.token))


def _open(request: SourceRequest) -> TownSource:
    if request.root is None:
        raise ConfigError("source town: the town's drives are not synthesised yet")
    options: TownSourceOptions = request.options
    extras = read_town_extras(request.root)
    inner = open_nuscenes(
        request,
        NuScenesOptions(version=options.version),
        dataset="synthetic",
        ego_dimensions_m=extras.ego_dimensions_m,
    )
    return TownSource(inner, extras)


SPEC = SourceSpec(
    name="town",
    help="the synthetic town, synthesised by the build itself (no --root)",
    options=TownSourceOptions,
    open=_open,
    prepare=_prepare,
    needs_root=False,
    default_camera="CAM_FRONT",
    worker_modules=("nova_data.town.source", "nova_data.sources.nuscenes.source"),
)
