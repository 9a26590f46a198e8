"""Each source's map elements for the vector columns: Waymo's are its map features' own
points and links (the town's Waymo export, and a hand-written map with neighbours); the
town's are the nuScenes reader's of its export; WOD-E2E has no map and says so."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest
import shapely

from nova_data.build import BuildConfig, build_shards
from nova_data.contract import load_contract
from nova_data.contract.arrow import table_to_records
from nova_data.features.map_vectors import MapVectorConfig
from nova_data.formats.protobuf_wire import Message
from nova_data.formats.tfrecord import write_records
from nova_data.map_elements import MAP_VECTOR_CLASSES, element_id_code
from nova_data.sources.nuscenes.map_expansion import load_vector_map
from nova_data.sources.waymo.map_features import read_map
from nova_data.town.config import TownConfig
from nova_data.town.export.nuscenes_map import town_vector_map
from nova_data.town.export.wod_e2e_export import export_wod_e2e
from nova_data.town.world.town import Town
from tests.conftest import SMALL_TOWN


def _tfrecord(root):
    (path,) = sorted(root.glob("tfrecord/*/*.tfrecord"))
    return path


@pytest.fixture(scope="module")
def town():
    return Town.generate(replace(SMALL_TOWN, scene_duration_s=3.0), 0)


def test_waymo_lanes_are_the_map_features_points_and_links(waymo_root, town):
    elements = read_map(_tfrecord(waymo_root), "segment").elements
    net = town.network
    ids = {lid: str(100 + i) for i, lid in enumerate(sorted(net.lanes))}
    index = {(int(elements.kinds[i]), elements.ids[i]): i for i in range(len(elements))}
    preds = net.predecessors()
    for lid, fid in ids.items():
        i = index[(0, fid)]
        np.testing.assert_allclose(elements.polyline(i), net.lanes[lid].centerline, atol=1e-6)
        assert {elements.ids[j] for j in elements.successors(i)} == {
            ids[s] for s in net.successors[lid]
        }
        assert {elements.ids[j] for j in elements.predecessors(i)} == {ids[p] for p in preds[lid]}
    kinds = np.bincount(elements.kinds, minlength=len(MAP_VECTOR_CLASSES))
    counts = dict(zip(MAP_VECTOR_CLASSES, kinds.tolist()))
    lay = town.layout
    assert counts["lane_centerline"] == len(net.lanes)
    assert counts["road_divider"] == len(lay.road_dividers)
    assert counts["lane_divider"] == len(lay.lane_dividers)
    assert counts["ped_crossing"] == len(lay.ped_crossings) > 0
    assert counts["stop_sign"] == sum(s.kind == "STOP_SIGN" for s in net.stop_lines.values())
    crossing = next(
        i for i in range(len(elements)) if MAP_VECTOR_CLASSES[elements.kinds[i]] == "ped_crossing"
    )
    assert np.array_equal(elements.polyline(crossing)[0], elements.polyline(crossing)[-1])


def _ego(points: np.ndarray, pose7: np.ndarray) -> np.ndarray:
    w, qx, qy, qz = pose7[3:7]
    yaw = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    rel = points - pose7[:2]
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], 1)


def _resample(points: np.ndarray, n: int) -> np.ndarray:
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    t = np.linspace(0.0, along[-1], n)
    return np.stack([np.interp(t, along, points[:, 0]), np.interp(t, along, points[:, 1])], 1)


def test_waymo_records_hold_the_lanes_in_the_ego_frame(waymo_root, town, tmp_path):
    cfg = BuildConfig(source="waymo", root=waymo_root, out=tmp_path / "o", map_vectors=True)
    assert not build_shards(replace(cfg, workers=1)).failed
    vec = cfg.record.map_vectors
    code = {
        element_id_code("lane_centerline", str(100 + i)): lid
        for i, lid in enumerate(sorted(town.network.lanes))
    }
    compared = 0
    contract = load_contract(cfg.record.contract_version)
    box = (-vec.range_x_m, -vec.range_y_m, vec.range_x_m, vec.range_y_m)
    for shard in sorted((tmp_path / "o").rglob("*.parquet")):
        for r in table_to_records(pq.read_table(shard), contract, cfg.record.dims):
            assert r["map_available"] and r["map_vec_valid"].any()
            for k in np.flatnonzero(r["map_vec_valid"]):
                lid = code.get(int(r["map_vec_id"][k]))
                if lid is None:
                    continue
                pts = _ego(town.network.lanes[lid].centerline, r["ego_pose"])
                # The test's own clip: the lane's pieces inside the window, each resampled.
                inside = shapely.clip_by_rect(shapely.LineString(pts), *box)
                pieces = [
                    _resample(np.asarray(g.coords), vec.points)
                    for g in getattr(inside, "geoms", [inside])
                    if g.length > 0
                ]
                err = min(np.abs(r["map_vec_points"][k] - p).max() for p in pieces)
                assert err < 1e-3, (r["record_id"], lid, err)
                compared += 1
    assert compared >= 100, compared


def _point(x, y):
    return Message().double(1, x).double(2, y).double(3, 0.0)


def _polyline(body, field, coords):
    for x, y in coords:
        body.message(field, _point(x, y))
    return body


def test_a_waymo_map_with_neighbours_and_every_feature_kind(tmp_path):
    def lane(fid, y, *, left=None, right=None, entry=(), packed=True, interpolating=False):
        body = Message().int(3, 1) if interpolating else Message()
        body = _polyline(body, 8, [(0.0, y), (30.0, y)])
        if packed:
            body.packed_ints(9, list(entry))
        else:
            for e in entry:
                body.int(9, e)
        body.packed_ints(10, [])
        for number, other in ((11, left), (12, right)):
            if other is not None:
                body.message(number, Message().int(1, other).int(2, 0).int(3, 1))
        return Message().int(1, fid).message(3, body)

    features = [
        lane(1, 0.0, left=2, right=3, entry=(4,)),
        lane(2, 3.5, right=1),
        lane(3, -3.5, left=1, entry=(4,), packed=False),
        lane(4, -20.0, interpolating=True),
        Message().int(1, 10).message(4, _polyline(Message().int(1, 7), 2, [(0, 1.7), (30, 1.7)])),
        Message().int(1, 11).message(4, _polyline(Message().int(1, 1), 2, [(0, -1.7), (30, -1.7)])),
        Message().int(1, 12).message(5, _polyline(Message().int(1, 1), 2, [(0, -5.5), (30, -5.5)])),
        Message()
        .int(1, 13)
        .message(8, _polyline(Message(), 1, [(5, -2), (8, -2), (8, 2), (5, 2)])),
        Message().int(1, 14).message(9, _polyline(Message(), 1, [(9, -2), (10, -2), (10, 2)])),
        Message()
        .int(1, 15)
        .message(7, Message().packed_ints(1, [1]).message(2, _point(29.0, -4.0))),
    ]
    offset = Message().double(1, 100.0).double(2, 200.0).double(3, 0.0)
    frame = Message()
    for f in features:
        frame.message(10, f)
    frame.message(11, offset)
    path = tmp_path / "segment.tfrecord"
    write_records(path, [frame.serialize()])
    elements = read_map(path, "segment").elements
    by_id = {elements.ids[i]: i for i in range(len(elements))}
    names = {fid: MAP_VECTOR_CLASSES[elements.kinds[i]] for fid, i in by_id.items()}
    assert names == {
        "1": "lane_centerline",
        "2": "lane_centerline",
        "3": "lane_centerline",
        "4": "lane_centerline",
        "10": "road_divider",
        "11": "lane_divider",
        "12": "road_boundary",
        "13": "ped_crossing",
        "15": "stop_sign",
    }  # the speed bump (14) has no vector class
    one = by_id["1"]
    assert elements.left[one] == by_id["2"] and elements.right[one] == by_id["3"]
    assert elements.predecessors(one).tolist() == [by_id["4"]]
    assert elements.predecessors(by_id["3"]).tolist() == [by_id["4"]]  # unpacked entry lanes
    # An interpolating lane is one through a junction.
    assert [bool(elements.junction[by_id[f]]) for f in "1234"] == [False, False, False, True]
    np.testing.assert_allclose(elements.polyline(one), [(-100.0, -200.0), (-70.0, -200.0)])
    np.testing.assert_allclose(elements.polyline(by_id["15"]), [(-71.0, -204.0)])
    ring = elements.polyline(by_id["13"])
    assert len(ring) == 5 and np.array_equal(ring[0], ring[-1])


def test_the_towns_elements_are_the_nuscenes_readers_of_its_export(nuscenes_root):
    town = Town.generate(SMALL_TOWN, 0)
    ours = town_vector_map(town).elements
    read = load_vector_map(nuscenes_root / "maps" / "expansion" / "boston-seaport.json").elements
    assert ours.ids == read.ids and len(ours) > 100
    # Lane connectors are the lanes through a junction.
    with open(nuscenes_root / "maps" / "expansion" / "boston-seaport.json") as f:
        connectors = {rec["token"] for rec in json.load(f)["lane_connector"]}
    lanes = np.flatnonzero(read.kinds == MAP_VECTOR_CLASSES.index("lane_centerline"))
    assert connectors and {read.ids[i] for i in lanes if read.junction[i]} == connectors
    for name, value in read.to_arrays().items():
        assert np.array_equal(getattr(ours, name), value), name


def test_a_source_without_a_map_says_so_and_leaves_every_row_empty(tmp_path):
    root = tmp_path / "e2e" / "val"
    export_wod_e2e(root, TownConfig(scene_duration_s=1.0), 3, 1, shards=1, image_scale=0.25)
    out = tmp_path / "out"
    cfg = BuildConfig(
        out=out, source="waymo-e2e", root=root, index_cache=tmp_path / "c", map_vectors=True
    )
    result = build_shards(cfg)
    assert not result.errors and result.records > 0
    contract = load_contract(cfg.record.contract_version)
    for shard in sorted(out.rglob("*.parquet")):
        for r in table_to_records(pq.read_table(shard), contract, cfg.record.dims):
            assert r["map_available"] is False or r["map_available"] == 0
            assert not r["map_vec_valid"].any() and (r["map_vec_class"] == -1).all()
            assert (r["map_vec_dropped"] == 0).all()


def test_vector_settings_change_the_config_hash_only_when_enabled():
    from nova_data.records import RecordConfig

    base = RecordConfig()
    off = RecordConfig(map_vectors=MapVectorConfig(points=30))
    on = RecordConfig(map_vectors=MapVectorConfig(enabled=True))
    assert off.config_hash == base.config_hash and "map_vectors" not in base.to_dict()
    assert on.config_hash != base.config_hash and on.contract_version == 5
    assert RecordConfig.from_dict(on.to_dict()) == on
