"""The WOD-E2E source as build-shards registers it (:mod:`nova_data.sources.registry`)."""

from __future__ import annotations

from dataclasses import dataclass

from nova_data.sources.protocol import SourceRequest, SourceSpec

__all__ = ["SPEC", "WaymoE2EOptions"]


@dataclass(frozen=True)
class WaymoE2EOptions:
    """The WOD-E2E source has no settings of its own (the shared ``--camera`` and
    ``--index-cache`` apply)."""


def _open(request: SourceRequest):
    from nova_data.sources.waymo_e2e.source import WaymoE2ESource

    return WaymoE2ESource(
        request.root,
        camera=request.camera or "FRONT",
        index_cache=request.index_cache,
        max_speed_mps=request.max_speed_mps,
    )


SPEC = SourceSpec(
    name="waymo-e2e",
    help="Waymo Open Dataset end-to-end driving (WOD-E2E) TFRecord shards",
    options=WaymoE2EOptions,
    open=_open,
    default_camera="FRONT",
    worker_modules=("nova_data.sources.waymo_e2e.source",),
    # A sequence's frames are spread over many shards of GBs: hashing them is a second read
    # of the dataset (1.38x a whole build in bench-wod-e2e), so it is asked for, not default.
    source_hashes=False,
)
