"""``synthesize``: the library call behind ``nova-data synth``, and :class:`SynthConfig`,
what the command is asked beside the town's own settings (TownConfig), each declared once
(:mod:`nova_data.config.settings`: synth's options are made from them)."""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from nova_data.config.check import check_declared
from nova_data.config.settings import CliForm, setting
from nova_data.errors import ConfigError
from nova_data.town.config import TownConfig

__all__ = ["AV2_SPLITS", "E2E_SPLITS", "FORMATS", "SynthConfig", "parse_image_size", "synthesize"]

FORMATS = ("nuscenes", "waymo", "waymo-e2e", "av2")
AV2_SPLITS = ("train", "val", "test")
E2E_SPLITS = ("training", "validation", "testing")


def parse_image_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` (``--image-size``) as (width, height) px; ConfigError otherwise."""
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise ConfigError(f"image size {text!r}: expected WIDTHxHEIGHT, e.g. 1600x900") from None
    return w, h


def _cpu_count() -> int:
    return os.cpu_count() or 1


@dataclass(frozen=True)
class SynthConfig:
    """What ``nova-data synth`` writes, beside the town's own settings."""

    out: Path = setting(
        help="Output folder (must not exist or be empty).",
        cli=CliForm(path="folder", required=True),
    )
    format: str = setting("nuscenes", "On-disk layout to write.", choices=FORMATS)
    scenes: int = setting(2, "Scenes (nuScenes), segments (Waymo) or logs (AV2) to drive.", low=1)
    seed: int = setting(0, "Town and traffic seed: same seed and options, same bytes.")
    image_size: tuple[int, int] | None = setting(
        None,
        "Camera WIDTHxHEIGHT [default: 1600x900 nuScenes, 1920x1280 Waymo, 2048x1550 AV2 ring "
        "cameras (ring_front_center HEIGHTxWIDTH)].",
        cli=CliForm(parse=parse_image_size),
    )
    e2e_split: str = setting(
        "validation",
        "waymo-e2e: the split written (validation carries rated trajectories, testing no future).",
        choices=E2E_SPLITS,
    )
    av2_split: str = setting(
        "val", "av2: the split folder written (test logs carry no annotations).", choices=AV2_SPLITS
    )
    e2e_scale: float = setting(
        0.25,
        "waymo-e2e: the cameras' size as a share of the release's (972x1079, 972x587, 972x551).",
        low=0.02,
        high=1.0,
    )
    e2e_traps: bool = setting(
        True,
        "waymo-e2e: reproduce the release's known problems (shuffled shards, zero "
        "timestamps, calibrations out of order and changing, indices past 0, short and "
        "missing ratings, differing lengths: docs/sources-waymo-e2e.md).",
        cli=CliForm(flag="--e2e-traps/--no-e2e-traps"),
    )
    workers: int = setting(
        1,
        "Scenes rendered in parallel.",
        low=1,
        cli=CliForm(default=_cpu_count, default_text="CPU count"),
    )

    def __post_init__(self) -> None:
        check_declared(self)

    def town(self, config: TownConfig) -> TownConfig:
        """``config`` with this synth's camera size (the nuScenes or the Waymo one)."""
        from dataclasses import replace

        if self.image_size is None:
            return config
        keys = {"waymo": "waymo_image_size", "av2": "av2_image_size"}
        key = keys.get(self.format, "image_size")
        return replace(config, **{key: self.image_size})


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
    av2_split: str = "val",
    traps: bool = True,
    image_scale: float = 0.25,
) -> Path:
    """Write ``scenes`` synthetic drives in ``fmt`` (nuscenes | waymo | waymo-e2e | av2)
    to ``out_dir``; ``split``: the Waymo end-to-end split written (training | validation |
    testing), ``av2_split`` the AV2 one (train | val | test), whether the release's known
    problems are reproduced (``traps``) and the cameras' size as a share of the release's
    (``image_scale``)."""
    if fmt == "nuscenes":
        from nova_data.town.export.nuscenes_export import export_nuscenes

        return export_nuscenes(out_dir, config, seed, scenes, workers=workers, progress=progress)
    if fmt == "waymo":
        from nova_data.town.export.waymo_export import export_waymo

        return export_waymo(out_dir, config, seed, scenes, workers=workers, progress=progress)
    if fmt == "av2":
        from nova_data.town.export.av2_export import export_av2

        return export_av2(
            out_dir, config, seed, scenes, split=av2_split, workers=workers, progress=progress
        )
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
