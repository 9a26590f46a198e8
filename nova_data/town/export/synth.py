"""``synthesize``: the library call behind ``nova-data synth``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from nova_data.errors import ConfigError
from nova_data.town.config import TownConfig

__all__ = ["FORMATS", "synthesize"]

FORMATS = ("nuscenes", "waymo", "waymo-e2e")


def synthesize(
    fmt: str,
    out_dir: Path,
    config: TownConfig,
    *,
    seed: int,
    scenes: int,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    split: str = "validation",
    traps: bool = True,
    image_scale: float = 0.25,
) -> Path:
    """Write ``scenes`` synthetic drives in ``fmt`` (nuscenes | waymo | waymo-e2e) to
    ``out_dir``; ``split``: the Waymo end-to-end split written (training | validation |
    testing), whether the release's known problems are reproduced (``traps``) and the
    cameras' size as a share of the release's (``image_scale``)."""
    if fmt == "nuscenes":
        from nova_data.town.export.nuscenes_export import export_nuscenes

        return export_nuscenes(out_dir, config, seed, scenes, workers=workers, progress=progress)
    if fmt == "waymo":
        from nova_data.town.export.waymo_export import export_waymo

        return export_waymo(out_dir, config, seed, scenes, workers=workers, progress=progress)
    if fmt == "waymo-e2e":
        from dataclasses import fields

        from nova_data.town.export.wod_e2e_export import E2ETraps, export_wod_e2e

        chosen = E2ETraps() if traps else E2ETraps(**{f.name: False for f in fields(E2ETraps)})
        return export_wod_e2e(
            out_dir,
            config,
            seed,
            scenes,
            split=split,
            traps=chosen,
            image_scale=image_scale,
            workers=workers,
            progress=progress,
        )
    raise ConfigError(f"format: {fmt!r} is not one of {FORMATS}")
