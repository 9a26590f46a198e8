"""The Waymo perception source as build-shards registers it (:mod:`nova_data.sources.registry`)."""

from __future__ import annotations

from dataclasses import dataclass

from nova_data.config.settings import setting
from nova_data.sources.protocol import SourceRequest, SourceSpec

__all__ = ["SPEC", "WaymoOptions"]


@dataclass(frozen=True)
class WaymoOptions:
    """The Waymo source's own settings (build-shards' options with ``--source waymo``)."""

    allow_empty_map: bool = setting(
        False, "Build segments that have no TFRecord map (records say map_available=false)."
    )


def _open(request: SourceRequest):
    from nova_data.sources.waymo.source import WaymoSource

    return WaymoSource(
        request.root,
        allow_empty_map=request.options.allow_empty_map,
        camera=request.camera or "FRONT",
        max_speed_mps=request.max_speed_mps,
    )


SPEC = SourceSpec(
    name="waymo",
    help="Waymo Open Dataset perception segments: v2 Parquet components or v1 TFRecords",
    options=WaymoOptions,
    open=_open,
    default_camera="FRONT",
    worker_modules=("nova_data.sources.waymo.source",),
)
