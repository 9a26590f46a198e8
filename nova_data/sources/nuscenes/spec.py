"""The nuScenes source as build-shards registers it (:mod:`nova_data.sources.registry`)."""

from __future__ import annotations

from dataclasses import dataclass

from nova_data.config.check import check_declared
from nova_data.config.settings import setting
from nova_data.sources.nuscenes.table_index import FINGERPRINTS
from nova_data.sources.protocol import SourceRequest, SourceSpec

__all__ = ["SPEC", "NuScenesOptions"]


@dataclass(frozen=True)
class NuScenesOptions:
    """The nuScenes source's own settings (build-shards' options with ``--source nuscenes``)."""

    version: str = setting("v1.0-mini", "nuScenes version folder (v1.0-mini, v1.0-trainval, ...).")
    index_fingerprint: str = setting(
        "quick",
        "How the index cache recognises unchanged tables: size, mtime and a hash of each "
        "table's first and last MiB (quick), or a hash of every byte (full).",
        choices=FINGERPRINTS,
        hashed=False,
    )

    def __post_init__(self) -> None:
        check_declared(self, "nuscenes.")


def open_nuscenes(request: SourceRequest, options: NuScenesOptions, **labels):
    """The NuScenesSource of ``request`` (``labels``: ``dataset`` and ``ego_dimensions_m``
    for a dataroot that is not nuScenes' own: the town's export)."""
    from nova_data.sources.nuscenes.source import NuScenesSource

    return NuScenesSource(
        request.root,
        options.version,
        camera=request.camera or "CAM_FRONT",
        index_cache=request.index_cache,
        index_fingerprint=options.index_fingerprint,
        max_speed_mps=request.max_speed_mps,
        index_verified=request.handoff,
        **labels,
    )


def _open(request: SourceRequest):
    return open_nuscenes(request, request.options)


SPEC = SourceSpec(
    name="nuscenes",
    help="a nuScenes dataroot: the version folder's tables, samples / sweeps, maps, can_bus",
    options=NuScenesOptions,
    open=_open,
    default_camera="CAM_FRONT",
)
