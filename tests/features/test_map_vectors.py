"""The vector-map columns cut from a map's elements: window, frame, resampling, per-class
maxima with the dropped counted, the lane graph as rows, long elements and ring starts."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from nova_data.errors import ConfigError, SourceError
from nova_data.features.map_vectors import MapVectorConfig, empty_vectors, map_vectors
from nova_data.map_elements import (
    MAP_VECTOR_CLASSES,
    MapElement,
    MapElements,
    element_id_code,
)
from nova_data.records import RecordConfig

CFG = MapVectorConfig(enabled=True)
LANE, DIVIDER, BOUNDARY = (
    MAP_VECTOR_CLASSES.index(n) for n in ("lane_centerline", "lane_divider", "road_boundary")
)


def _rows(out: dict, cls: str) -> np.ndarray:
    return np.flatnonzero(
        out["map_vec_valid"] & (out["map_vec_class"] == MAP_VECTOR_CLASSES.index(cls))
    )


def test_a_straight_lane_is_clipped_to_the_window_and_resampled_in_the_ego_frame():
    lane = MapElement("lane_centerline", "a", [(100.0, 200.0 - 80.0), (100.0, 200.0 + 80.0)])
    elements = MapElements.build([lane], "test")
    # Ego at (100, 190) heading north (+y): the lane runs straight ahead, through the ego.
    out = map_vectors(elements, 100.0, 190.0, np.pi / 2, CFG)
    (row,) = _rows(out, "lane_centerline")
    pts = out["map_vec_points"][row]
    assert pts.shape == (CFG.points, 2) and pts.dtype == np.float32
    np.testing.assert_allclose(pts[:, 0], np.linspace(-30.0, 30.0, CFG.points), atol=1e-4)
    np.testing.assert_allclose(pts[:, 1], 0.0, atol=1e-4)
    assert out["map_vec_id"][row] == element_id_code("lane_centerline", "a")
    assert out["map_vec_dropped"].tolist() == [0] * len(MAP_VECTOR_CLASSES)


def test_the_window_is_wider_along_x_than_along_y():
    # A line crossing the road 20 m to the left is outside (|y| > 15); 20 m ahead, inside.
    left = MapElement("lane_divider", "left", [(-5.0, 20.0), (5.0, 20.0)])
    ahead = MapElement("lane_divider", "ahead", [(20.0, -5.0), (20.0, 5.0)])
    out = map_vectors(MapElements.build([left, ahead], "test"), 0.0, 0.0, 0.0, CFG)
    (row,) = _rows(out, "lane_divider")
    assert out["map_vec_id"][row] == element_id_code("lane_divider", "ahead")
    np.testing.assert_allclose(out["map_vec_points"][row][[0, -1]], [[20, -5], [20, 5]], atol=1e-5)


def test_a_class_maximum_keeps_the_nearest_and_counts_the_rest():
    lines = [
        MapElement("lane_divider", str(k), [(-10.0, k - 7.0), (10.0, k - 7.0)]) for k in range(15)
    ]
    cfg = MapVectorConfig(enabled=True, max_lane_divider=3)
    out = map_vectors(MapElements.build(lines, "test"), 0.0, 0.0, 0.0, cfg)
    rows = _rows(out, "lane_divider")
    assert len(rows) == 3
    assert sorted(abs(out["map_vec_points"][rows][:, 0, 1]).round(3).tolist()) == [0.0, 1.0, 1.0]
    assert out["map_vec_dropped"][DIVIDER] == 12
    assert out["map_vec_valid"].sum() == 3 and cfg.elements == len(out["map_vec_valid"])


def test_rows_are_grouped_by_class_in_contract_order():
    elements = MapElements.build(
        [
            MapElement("road_boundary", "b", [(-10.0, 5.0), (10.0, 5.0)]),
            MapElement("lane_centerline", "l", [(-10.0, 0.0), (10.0, 0.0)]),
            MapElement("stop_sign", "s", [(3.0, 4.0)]),
        ],
        "test",
    )
    out = map_vectors(elements, 0.0, 0.0, 0.0, CFG)
    starts = np.concatenate([[0], np.cumsum(CFG.maxima)])
    assert out["map_vec_class"][starts[LANE]] == LANE
    assert out["map_vec_class"][starts[BOUNDARY]] == BOUNDARY
    sign = starts[MAP_VECTOR_CLASSES.index("stop_sign")]
    np.testing.assert_allclose(out["map_vec_points"][sign], np.tile([3.0, 4.0], (CFG.points, 1)))
    padding = ~out["map_vec_valid"]
    assert (out["map_vec_class"][padding] == -1).all() and (
        out["map_vec_points"][padding] == 0
    ).all()


def test_the_lane_graph_points_at_rows_of_the_same_record():
    a = MapElement("lane_centerline", "a", [(-20.0, 0.0), (0.0, 0.0)], successors=("b", "c"))
    b = MapElement("lane_centerline", "b", [(0.0, 0.0), (20.0, 0.0)], predecessors=("a",), left="c")
    c = MapElement("lane_centerline", "c", [(0.0, 0.0), (20.0, 6.0)], predecessors=("a",))
    far = MapElement("lane_centerline", "far", [(500.0, 0.0), (520.0, 0.0)], predecessors=("b",))
    b = MapElement(**{**b.__dict__, "successors": ("far",)})
    out = map_vectors(MapElements.build([a, b, c, far], "test"), 0.0, 0.0, 0.0, CFG)
    row = {int(out["map_vec_id"][k]): k for k in _rows(out, "lane_centerline")}
    ra, rb, rc = (row[element_id_code("lane_centerline", t)] for t in "abc")
    assert sorted(out["map_vec_successors"][ra][:2].tolist()) == sorted([rb, rc])
    assert out["map_vec_successors"][ra][2:].tolist() == [-1, -1]
    assert out["map_vec_predecessors"][rb][0] == ra and out["map_vec_predecessors"][rc][0] == ra
    assert out["map_vec_left"][rb] == rc and out["map_vec_right"][rb] == -1
    assert (out["map_vec_successors"][rb] == -1).all()  # "far" is outside the window


def test_a_lane_through_a_junction_is_flagged_in_its_row():
    a = MapElement("lane_centerline", "a", [(-20.0, 0.0), (0.0, 0.0)])
    j = MapElement("lane_centerline", "j", [(0.0, 0.0), (20.0, 0.0)], junction=True)
    elements = MapElements.build([a, j], "test")
    assert elements.junction.tolist() == [False, True]
    out = map_vectors(elements, 0.0, 0.0, 0.0, CFG)
    row = {int(out["map_vec_id"][k]): k for k in _rows(out, "lane_centerline")}
    assert not out["map_vec_junction"][row[element_id_code("lane_centerline", "a")]]
    assert out["map_vec_junction"][row[element_id_code("lane_centerline", "j")]]
    assert not out["map_vec_junction"][~out["map_vec_valid"]].any()


def test_an_outline_is_clipped_closed():
    crossing = MapElement(
        "ped_crossing", "x", [(25.0, -3.0), (40.0, -3.0), (40.0, 3.0), (25.0, 3.0), (25.0, -3.0)]
    )
    out = map_vectors(MapElements.build([crossing], "test"), 0.0, 0.0, 0.0, CFG)
    (row,) = _rows(out, "ped_crossing")
    pts = out["map_vec_points"][row].astype(np.float64)
    np.testing.assert_allclose(pts[0], pts[-1], atol=1e-5)
    assert pts[:, 0].max() <= 30.0 + 1e-5
    # Points evenly spaced by arc length cut the corners a little (as MapTR's do).
    assert shapely.Polygon(pts).area == pytest.approx(5.0 * 6.0, rel=0.03)


def test_a_long_boundary_gives_the_pieces_clipping_the_whole_line_gives():
    # A 2 km circle of 20,000 points: the window query meets a few chunks of it, and the
    # pieces are those of clipping the whole ring (the ring's start lies in the window).
    t = np.linspace(0.0, 2 * np.pi, 20001)
    ring = np.stack([318.0 * np.cos(t), 318.0 * np.sin(t)], 1)
    ring[-1] = ring[0]
    elements = MapElements.build([MapElement("road_boundary", "ring", ring)], "test")
    for x, y, yaw in [(318.0, 0.0, 1.0), (0.0, 310.0, 0.2), (-300.0, -100.0, -2.0)]:
        out = map_vectors(elements, x, y, yaw, CFG)
        rows = _rows(out, "road_boundary")
        c, s = np.cos(yaw), np.sin(yaw)
        rel = ring - (x, y)
        ego = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], 1)
        whole = shapely.clip_by_rect(shapely.LineString(ego), -30.0, -15.0, 30.0, 15.0)
        parts = [g for g in getattr(whole, "geoms", [whole]) if g.length > 0]
        joined = shapely.line_merge(shapely.MultiLineString(parts)) if len(parts) > 1 else parts[0]
        expect = list(getattr(joined, "geoms", [joined]))
        assert len(rows) == len(expect), (x, y)
        got = sorted(shapely.LineString(out["map_vec_points"][k]).length for k in rows)
        np.testing.assert_allclose(got, sorted(g.length for g in expect), rtol=1e-3)


def test_no_element_in_the_window_leaves_every_row_padding():
    far = MapElements.build([MapElement("lane_divider", "d", [(900.0, 0.0), (950.0, 0.0)])], "t")
    out = map_vectors(far, 0.0, 0.0, 0.0, CFG)
    empty = empty_vectors(CFG)
    assert set(out) == set(empty)
    for name, value in out.items():
        np.testing.assert_array_equal(value, empty[name])


def test_elements_round_trip_through_their_arrays_and_refuse_arrays_that_do_not_fit():
    lanes = [
        MapElement("lane_centerline", "a", [(0.0, 0.0), (5.0, 0.0)], successors=("b",)),
        MapElement(
            "lane_centerline", "b", [(5.0, 0.0), (9.0, 1.0), (12.0, 3.0)], predecessors=("a",)
        ),
    ]
    elements = MapElements.build(lanes, "test")
    back = MapElements.from_arrays(elements.to_arrays(), list(elements.ids))
    np.testing.assert_array_equal(back.points, elements.points)
    np.testing.assert_array_equal(back.chunk_bounds, elements.chunk_bounds)
    assert back.successors(0).tolist() == [1] and back.predecessors(1).tolist() == [0]
    arrays = elements.to_arrays()
    with pytest.raises(ValueError, match="succ"):
        MapElements.from_arrays({**arrays, "succ": np.array([7], np.int32)}, list(elements.ids))
    with pytest.raises(ValueError, match="points"):
        MapElements.from_arrays({**arrays, "points": arrays["points"][:, :1]}, list(elements.ids))
    with pytest.raises(ValueError, match="ids"):
        MapElements.from_arrays(arrays, "ab")


def test_bad_elements_and_settings_are_refused_by_name():
    with pytest.raises(SourceError, match="lane_centerline nan-lane"):
        MapElements.build([MapElement("lane_centerline", "nan-lane", [(0.0, np.nan)])], "map.json")
    with pytest.raises(SourceError, match="unknown class 'kerb'"):
        MapElements.build([MapElement("kerb", "k", [(0.0, 0.0)])], "map.json")
    with pytest.raises(ConfigError, match=r"record\.map_vectors\.points"):
        RecordConfig(map_vectors=MapVectorConfig(points=1))
    with pytest.raises(ConfigError, match=r"record\.map_vectors\.range_x_m"):
        RecordConfig(map_vectors=MapVectorConfig(range_x_m=0.0))
