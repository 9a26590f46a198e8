"""``synthesize``: the library call behind ``nova-data synth``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from nova_data.errors import ConfigError
from nova_data.town.config import TownConfig

__all__ = ["FORMATS", "synthesize"]

FORMATS = ("nuscenes", "waymo")


def synthesize(
    fmt: str,
    out_dir: Path,
    config: TownConfig,
    *,
    seed: int,
    scenes: int,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Write ``scenes`` synthetic drives in ``fmt`` (nuscenes | waymo) to ``out_dir``."""
    if fmt == "nuscenes":
        from nova_data.town.nuscenes_export import export_nuscenes

        return export_nuscenes(out_dir, config, seed, scenes, workers=workers, progress=progress)
    if fmt == "waymo":
        from nova_data.town.waymo_export import export_waymo

        return export_waymo(out_dir, config, seed, scenes, workers=workers, progress=progress)
    raise ConfigError(f"format: {fmt!r} is not one of {FORMATS}")
