"""The Argoverse 2 Sensor source as build-shards registers it
(:mod:`nova_data.sources.registry`)."""

from __future__ import annotations

from dataclasses import dataclass

from nova_data.sources.protocol import SourceRequest, SourceSpec

__all__ = ["SPEC", "AV2Options"]


@dataclass(frozen=True)
class AV2Options:
    """The AV2 source has no settings of its own (the shared ``--camera`` applies: one of
    the seven ring cameras)."""


def _open(request: SourceRequest):
    from nova_data.sources.av2.source import AV2Source

    return AV2Source(
        request.root,
        camera=request.camera or "ring_front_center",
        max_speed_mps=request.max_speed_mps,
    )


SPEC = SourceSpec(
    name="av2",
    help="Argoverse 2 Sensor logs (<split>/<log_id>/ with Feather tables, sweeps and images)",
    options=AV2Options,
    open=_open,
    default_camera="ring_front_center",
    worker_modules=("nova_data.sources.av2.source",),
)
