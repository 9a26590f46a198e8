"""The parsed-map cache: same geometries and tiles as a parse, invalidation, damage, queries."""

from __future__ import annotations

import json
import logging
import shutil

import numpy as np
import pytest
import shapely

from nova_data.errors import ConfigError, SourceError
from nova_data.features.map_raster import MapRasterConfig, SceneTiles, rasterize_vector
from nova_data.log_objects import VectorMap
from nova_data.sources.nuscenes.map_cache import cached_vector_map
from nova_data.sources.nuscenes.map_expansion import load_vector_map


@pytest.fixture
def expansion(nuscenes_root, tmp_path):
    """A private copy of the town's map expansion file."""
    src = nuscenes_root / "maps" / "expansion" / "boston-seaport.json"
    dst = tmp_path / "maps" / "boston-seaport.json"
    dst.parent.mkdir()
    shutil.copy(src, dst)
    return dst


def _entries(cache):
    return sorted(p for p in (cache / "nuscenes-map").iterdir() if not p.name.startswith("."))


def test_a_cached_map_has_the_parsed_geometries_and_tiles(expansion, tmp_path):
    parsed = load_vector_map(expansion)
    cache = tmp_path / "cache"
    first = cached_vector_map(expansion, cache)  # parsed, then written
    again = cached_vector_map(expansion, cache)  # read back from the cache
    assert len(_entries(cache)) == 1
    assert list(again.layers) == list(parsed.layers) and again.location == "boston-seaport"
    for layer in parsed.layers:
        got, want = again.layers[layer], parsed.layers[layer]
        assert len(got) == len(want) > 0 or layer == "traffic_light"
        assert all(g.equals_exact(w, 0.0) for g, w in zip(got, want)), layer
    cfg = MapRasterConfig()
    centre = np.array(parsed.layers["lane"][3].centroid.coords[0])
    track = centre + np.array([[0.0, 0.0], [60.0, 20.0], [120.0, -30.0]])
    tiles = [SceneTiles(m, track, cfg, 40.0) for m in (parsed, first, again)]
    for (x, y), yaw in zip(track + 3.0, (0.2, 1.4, -2.5)):
        want = tiles[0].tile(x, y, yaw)
        assert want.any()
        for t in tiles[1:]:
            assert np.array_equal(t.tile(x, y, yaw), want)
        assert np.array_equal(
            rasterize_vector(again, x, y, yaw, cfg), rasterize_vector(parsed, x, y, yaw, cfg)
        )


def test_a_changed_expansion_is_parsed_again_and_its_old_cache_removed(expansion, tmp_path):
    cache = tmp_path / "cache"
    cached_vector_map(expansion, cache)
    (old,) = _entries(cache)
    data = json.loads(expansion.read_text())
    data["lane"] = data["lane"][:-1]
    expansion.write_text(json.dumps(data))
    vmap = cached_vector_map(expansion, cache)
    (new,) = _entries(cache)
    assert new != old and len(vmap.layers["lane"]) == len(load_vector_map(expansion).layers["lane"])


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete", "meta"])
def test_a_damaged_cache_is_rebuilt_with_a_warning(expansion, tmp_path, caplog, damage):
    cache = tmp_path / "cache"
    cached_vector_map(expansion, cache)
    (entry,) = _entries(cache)
    wkb = entry / "lane.wkb"
    if damage == "flip":
        data = bytearray(wkb.read_bytes())
        data[len(data) // 2] ^= 0xFF
        wkb.write_bytes(bytes(data))
    elif damage == "truncate":
        wkb.write_bytes(wkb.read_bytes()[:-9])
    elif damage == "delete":
        wkb.unlink()
    else:
        (entry / "map.json").write_text("{not json")
    with caplog.at_level(logging.WARNING):
        vmap = cached_vector_map(expansion, cache)
    assert any("parsing the map expansion again" in r.getMessage() for r in caplog.records)
    want = load_vector_map(expansion).layers["lane"]
    assert all(g.equals_exact(w, 0.0) for g, w in zip(vmap.layers["lane"], want))
    assert len(vmap.layers["lane"]) == len(want)
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        cached_vector_map(expansion, cache)  # the rebuilt cache is whole again
    assert not caplog.records and len(_entries(cache)) == 1


def test_two_locations_with_equal_bytes_keep_their_names(expansion, tmp_path):
    other = expansion.with_name("singapore-onenorth.json")
    shutil.copy2(expansion, other)  # same size, mtime and bytes
    cache = tmp_path / "cache"
    assert cached_vector_map(expansion, cache).location == "boston-seaport"
    assert cached_vector_map(other, cache).location == "singapore-onenorth"


def test_repairs_are_reported_on_every_load(expansion, tmp_path, caplog):
    data = json.loads(expansion.read_text())
    corners = [(0.0, 0.0), (10.0, 10.0), (10.0, 0.0), (0.0, 10.0)]  # a bow tie: invalid
    data["node"] += [{"token": f"bowtie-{k}", "x": x, "y": y} for k, (x, y) in enumerate(corners)]
    poly = next(p for p in data["polygon"] if p["token"] == data["walkway"][0]["polygon_token"])
    poly["exterior_node_tokens"] = [f"bowtie-{k}" for k in range(4)]
    poly["holes"] = []
    expansion.write_text(json.dumps(data))
    cache = tmp_path / "cache"
    parsed = cached_vector_map(expansion, cache)
    assert len(parsed.repairs) == 1 and "repaired into 2 polygon(s)" in parsed.repairs[0]
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        again = cached_vector_map(expansion, cache)
    assert again.repairs == parsed.repairs
    assert any(parsed.repairs[0] in r.getMessage() for r in caplog.records)
    assert len(again.layers["walkway"]) == len(parsed.layers["walkway"])


def test_an_unwritable_cache_folder_is_a_clear_error(expansion, tmp_path):
    cache = tmp_path / "not-a-folder"
    cache.write_text("a file where the cache folder should be")  # unwritable, even for root
    with pytest.raises(ConfigError, match=r"not-a-folder.*cached map.*--index-cache"):
        cached_vector_map(expansion, cache)


def test_queries_return_every_box_that_meets_the_region_in_layer_order():
    rng = np.random.default_rng(3)
    boxes = [shapely.box(x, y, x + w, y + h) for x, y, w, h in rng.uniform(0, 50, (300, 4))]
    lines = [shapely.LineString(rng.uniform(0, 100, (3, 2))) for _ in range(100)]
    vmap = VectorMap("test", {"area": boxes, "line": lines})
    blobs = {name: vmap.to_wkb(name) for name in ("area", "line")}
    lazy = VectorMap.from_wkb("test", blobs)
    for x0, y0, x1, y1 in [(10, 10, 20, 20), (0, 0, 100, 100), (-5, -5, -1, -1), (50, 50, 50, 50)]:
        region = shapely.box(x0, y0, x1, y1)
        for name, geoms in (("area", boxes), ("line", lines)):
            want = [g for g in geoms if shapely.box(*g.bounds).intersects(region)]
            for m in (vmap, lazy):
                got = m.query(name, (x0, y0, x1, y1))
                assert [g.wkb for g in got] == [g.wkb for g in want]
    touching = VectorMap("t", {"a": [shapely.box(0, 0, 1, 1)]})
    assert len(touching.query("a", (1, 1, 2, 2))) == 1  # touching counts, as STRtree's did
    with pytest.raises(SourceError, match="no layer 'b'"):
        touching.query("b", (0, 0, 1, 1))
    bounds, offsets, blob = vmap.to_wkb("area")
    with pytest.raises(SourceError, match="offsets do not fit"):
        VectorMap.from_wkb("test", {"area": (bounds, offsets[:-1], blob)})


def _same_elements(a, b) -> None:
    assert a.ids == b.ids
    for name, value in a.to_arrays().items():
        assert np.array_equal(value, getattr(b, name)), name


def test_a_cached_map_keeps_the_vector_elements(expansion, tmp_path):
    parsed = load_vector_map(expansion).elements
    cache = tmp_path / "cache"
    cached_vector_map(expansion, cache)
    again = cached_vector_map(expansion, cache).elements
    assert len(parsed) > 100
    _same_elements(again, parsed)


@pytest.mark.parametrize("damage", ["flip", "ids"])
def test_damaged_cached_elements_are_rebuilt_with_a_warning(expansion, tmp_path, caplog, damage):
    cache = tmp_path / "cache"
    cached_vector_map(expansion, cache)
    (entry,) = _entries(cache)
    if damage == "flip":
        path = entry / "elements.points.npy"
        data = bytearray(path.read_bytes())
        data[-5] ^= 0xFF
        path.write_bytes(bytes(data))
    else:
        (entry / "elements.ids.json").unlink()
    with caplog.at_level(logging.WARNING):
        vmap = cached_vector_map(expansion, cache)
    assert any("parsing the map expansion again" in r.getMessage() for r in caplog.records)
    _same_elements(vmap.elements, load_vector_map(expansion).elements)
