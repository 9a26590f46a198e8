"""The vector-map columns' cost per key frame on a real-scale map (``make bench-map-vectors``,
``python benchmarks/bench_map_vectors.py [--grid 9 --frames 300 --repeats 5]``).

Writes the nuScenes map expansion of a town with real-scale map element counts
(``--grid 9``: ~800 lanes and connectors, ~185,000 nodes, 45 MB of JSON), reads it as a
build does (parsed once into the map cache, then loaded from it), and at ``--frames``
ego poses on its lanes (heading along them) times, on one thread:

* ``map_vectors`` for the default window (60 x 30 m, 20 points, 160 rows): the cost the
  option adds to a key frame;
* the map raster tile of the same pose (``SceneTiles.tile``, 256 x 256, 8 layers), the
  baseline in the same command: what every record already pays for its map.

Each is the median over the poses of the best of ``--repeats``; the ratio is vectors /
raster. It also prints the first parse with the vector elements and a cached load.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from nova_data.engine import limit_threads
from nova_data.features.map_raster import MapRasterConfig, SceneTiles
from nova_data.features.map_vectors import MapVectorConfig, map_vectors
from nova_data.sources.nuscenes.map_cache import cached_vector_map
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_map import build_map_expansion
from nova_data.town.world.town import Town


def _poses(elements, count: int, seed: int) -> np.ndarray:
    """(count, 3) x, y, yaw: points on random lane centrelines, heading along them."""
    rng = np.random.default_rng(seed)
    lanes = np.flatnonzero(elements.kinds == 0)
    out = []
    while len(out) < count:
        line = elements.polyline(int(rng.choice(lanes)))
        if len(line) < 2:
            continue
        i = int(rng.integers(len(line) - 1))
        d = line[i + 1] - line[i]
        out.append((*line[i], np.arctan2(d[1], d[0])))
    return np.array(out)


def _best_ms(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", type=int, default=9, help="junctions per side of the town")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    limit_threads()
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-vectors-"))
    town = Town.generate(replace(TownConfig(), grid=(args.grid, args.grid)), 0)
    doc = build_map_expansion(town)
    path = tmp / "maps" / "boston-seaport.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(doc))
    t = time.perf_counter()
    cached_vector_map(path, tmp / "cache")
    parse_s = time.perf_counter() - t
    t = time.perf_counter()
    vmap = cached_vector_map(path, tmp / "cache")
    load_s = time.perf_counter() - t
    elements = vmap.elements
    lanes = len(doc["lane"]) + len(doc["lane_connector"])
    print(
        f"map: {lanes} lanes and connectors, {len(doc['node']):,} nodes, "
        f"{path.stat().st_size / 1e6:.0f} MB; {len(elements)} elements, "
        f"{len(elements.points):,} points; first parse {parse_s:.2f} s, cached load "
        f"{load_s:.2f} s"
    )
    poses = _poses(elements, args.frames, 0)
    cfg = MapVectorConfig(enabled=True)
    tiles = SceneTiles(vmap, poses[:, :2], MapRasterConfig(), MapRasterConfig().radius_m * 1.5 + 2)
    vec_ms, tile_ms, rows = [], [], []
    for x, y, yaw in poses:
        out = map_vectors(elements, x, y, yaw, cfg)
        tiles.tile(x, y, yaw)  # the region drawn before timing, as a scene's first frame does
        rows.append(int(out["map_vec_valid"].sum()))
        pose = (float(x), float(y), float(yaw))
        vec_ms.append(_best_ms(lambda p=pose: map_vectors(elements, *p, cfg), args.repeats))
        tile_ms.append(_best_ms(lambda p=pose: tiles.tile(*p), args.repeats))
    v, r = statistics.median(vec_ms), statistics.median(tile_ms)
    p95 = float(np.percentile(vec_ms, 95))
    print(
        f"{args.frames} key frames, median of best-of-{args.repeats}, one thread: "
        f"map_vectors {v:.3f} ms (p95 {p95:.3f} ms, {statistics.median(rows):.0f} rows "
        f"held), raster tile {r:.3f} ms; vectors / raster = {v / r:.2f}x"
    )


if __name__ == "__main__":
    main()
