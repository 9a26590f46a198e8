"""Both dataset readers have the shape build-shards depends on (sources/protocol.py)."""

from __future__ import annotations

from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.sources.protocol import Source
from nova_data.sources.waymo.source import WaymoSource


def test_the_nuscenes_and_waymo_readers_are_sources(nuscenes_root, waymo_root):
    for source in (NuScenesSource(nuscenes_root, "v1.0-mini"), WaymoSource(waymo_root)):
        assert isinstance(source, Source)
        names = source.scene_names()
        assert names and "logfile" in source.log_of(names[0])
        assert source.load(names[0], with_map=False).frames
