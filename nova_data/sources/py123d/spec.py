"""The py123d source as build-shards registers it (:mod:`nova_data.sources.registry`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from nova_data.config.settings import CliForm, setting
from nova_data.sources.protocol import SourceRequest, SourceSpec

__all__ = ["SPEC", "Py123dOptions"]


@dataclass(frozen=True)
class Py123dOptions:
    """The py123d source's own settings (build-shards' options with ``--source py123d``)."""

    sensor_root: Path | None = setting(
        None,
        "Where the logs' path-stored sensor files resolve: the dataset py123d converted "
        "(its NUSCENES_DATA_ROOT, AV2_DATA_ROOT/sensor) [default: --root].",
        cli=CliForm(path="dir"),
    )


def _open(request: SourceRequest):
    from nova_data.sources.py123d.source import Py123dSource

    return Py123dSource(
        request.root,
        camera=request.camera or "pcam_f0",
        sensor_root=request.options.sensor_root,
        max_speed_mps=request.max_speed_mps,
    )


SPEC = SourceSpec(
    name="py123d",
    help="py123d logs (logs/<split>/<log>/*.arrow and maps/), any dataset py123d converts",
    options=Py123dOptions,
    open=_open,
    default_camera="pcam_f0",
    worker_modules=("nova_data.sources.py123d.source",),
)
