"""Conformance: the lane centrelines and lane graph of the vector-map columns equal the
official nuscenes-devkit's (``discretize_lanes``, ``get_outgoing_lane_ids``,
``get_incoming_lane_ids``), on the town's export and on a map of curved arcline paths the
town did not write (tests/sources/curved_map.py), map-wide and in built records.

The devkit runs in its own venv (NOVA_DEVKIT_PYTHON, set by ``make test``); without it
the tests skip with a reason.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.contract import load_contract
from nova_data.contract.arrow import table_to_records
from nova_data.map_elements import element_id_code
from nova_data.sources.nuscenes.map_expansion import load_vector_map
from tests.devkit_run import run_devkit_script
from tests.sources.curved_map import write_curved_map

pytestmark = pytest.mark.slow  # the official devkit in its own venv

LOCATION = "boston-seaport"
RESOLUTION_M = 0.05  # the devkit's discretisation step (chords of a 6 m arc: < 0.1 mm off)
POINTS = 20
TOLERANCE_M = 0.01


def _devkit_lanes(root: Path) -> dict:
    out = run_devkit_script("devkit_lanes.py", root, LOCATION, RESOLUTION_M)
    return json.loads(out.strip().splitlines()[-1])


def _resample(points: np.ndarray, n: int = POINTS) -> np.ndarray:
    """(n, 2) points evenly spaced by arc length along ``points`` (the test's own)."""
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], step > 1e-9])
    points = points[keep]
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    t = np.linspace(0.0, along[-1], n)
    return np.stack([np.interp(t, along, points[:, 0]), np.interp(t, along, points[:, 1])], 1)


def _compare_map(expansion: Path, devkit: dict) -> int:
    """Every lane of our reader against the devkit's; returns how many were compared."""
    elements = load_vector_map(expansion).elements
    lanes = {
        elements.ids[i]: i
        for i in range(len(elements))
        if elements.kinds[i] == 0  # lane_centerline
    }
    assert set(lanes) == set(devkit), "the lanes and connectors differ"
    for token, i in lanes.items():
        ours = _resample(elements.polyline(i))
        theirs = _resample(np.array(devkit[token]["points"]))
        err = float(np.abs(ours - theirs).max())
        assert err < TOLERANCE_M, f"lane {token}: {err:.4f} m from the devkit's centreline"
        succ = {elements.ids[j] for j in elements.successors(i)}
        pred = {elements.ids[j] for j in elements.predecessors(i)}
        assert succ == set(devkit[token]["outgoing"]), token
        assert pred == set(devkit[token]["incoming"]), token
    return len(lanes)


@pytest.fixture(scope="module")
def curved_root(tmp_path_factory, nuscenes_root) -> Path:
    """The town's one-scene export with its map replaced by curved lanes around its ego
    path (every 15 m)."""
    root = tmp_path_factory.mktemp("curved") / "nuscenes"
    shutil.copytree(nuscenes_root, root)
    poses = json.loads(next(root.glob("*/ego_pose.json")).read_text())
    xyyaw, last = [], None
    for p in sorted(poses, key=lambda p: p["timestamp"]):
        x, y = p["translation"][:2]
        w, qx, qy, qz = p["rotation"]
        yaw = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        if last is None or np.hypot(x - last[0], y - last[1]) > 15.0:
            xyyaw.append((x, y, yaw))
            last = (x, y)
    write_curved_map(root, LOCATION, np.array(xyyaw))
    return root


def test_town_export_lanes_equal_the_devkits(nuscenes_root):
    devkit = _devkit_lanes(nuscenes_root)
    assert _compare_map(nuscenes_root / "maps" / "expansion" / f"{LOCATION}.json", devkit) > 50


def test_curved_arcline_lanes_equal_the_devkits(curved_root):
    devkit = _devkit_lanes(curved_root)
    shapes = {
        p["shape"]
        for paths in json.loads(
            (curved_root / "maps" / "expansion" / f"{LOCATION}.json").read_text()
        )["arcline_path_3"].values()
        for p in paths
    }
    assert shapes == {"LSL", "LSR", "RSL", "RSR", "LRL", "RLR"}
    assert _compare_map(curved_root / "maps" / "expansion" / f"{LOCATION}.json", devkit) >= 8


def _ego_frame(points: np.ndarray, pose7: np.ndarray) -> np.ndarray:
    x, y, (w, qx, qy, qz) = pose7[0], pose7[1], pose7[3:7]
    yaw = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    rel = points - (x, y)
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], 1)


def test_built_records_hold_the_devkits_lanes_and_graph(curved_root, tmp_path):
    devkit = _devkit_lanes(curved_root)
    cfg = BuildConfig(root=curved_root, out=tmp_path / "out", map_vectors=True, workers=1)
    result = build_shards(cfg)
    assert not result.failed and result.records > 0
    rx, ry = cfg.record.map_vectors.range_x_m, cfg.record.map_vectors.range_y_m
    code = {element_id_code("lane_centerline", t): t for t in devkit}
    compared = linked = 0
    contract = load_contract(cfg.record.contract_version)
    for shard in sorted((tmp_path / "out").rglob("*.parquet")):
        for r in table_to_records(pq.read_table(shard), contract, cfg.record.dims):
            rows = {int(r["map_vec_id"][k]): k for k in np.flatnonzero(r["map_vec_valid"])}
            for row_id, k in rows.items():
                token = code.get(row_id)
                if token is None:
                    continue
                pts = _ego_frame(np.array(devkit[token]["points"]), r["ego_pose"])
                if np.abs(pts[:, 0]).max() > rx - 0.5 or np.abs(pts[:, 1]).max() > ry - 0.5:
                    continue  # clipped by the window: its piece is not the whole lane
                err = np.abs(r["map_vec_points"][k] - _resample(pts)).max()
                assert err < TOLERANCE_M, f"{r['record_id']} lane {token}: {err:.4f} m off"
                compared += 1
                for j in r["map_vec_successors"][k][r["map_vec_successors"][k] >= 0]:
                    assert code[int(r["map_vec_id"][j])] in devkit[token]["outgoing"]
                    linked += 1
                for j in r["map_vec_predecessors"][k][r["map_vec_predecessors"][k] >= 0]:
                    assert code[int(r["map_vec_id"][j])] in devkit[token]["incoming"]
                    linked += 1
    assert compared >= 10 and linked >= 4, (compared, linked)
