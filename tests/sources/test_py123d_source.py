"""``build-shards --source py123d`` cross-checked against our own nuScenes reader: the
town's six-camera nuScenes export (official scene names) converted by py123d's own
converter in its venv (tests/py123d/convert.py), built by the py123d source, agrees with
the direct nuScenes build of the same export record by record; then the camera choice
and bad input (a log whose sync table does not read, a sensor file that is missing, box
labels of an enum not read), each named, the other log built."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.errors import ConfigError
from nova_data.reading.check import validate_dataset
from nova_data.reading.shards import read_manifest
from nova_data.sources.py123d.source import Py123dSource


def _build(source: str, root: Path, out: Path, record, **options):
    cfg = BuildConfig(out=out, source=source, root=root, record=record, **options)
    return build_shards(cfg)


def _records(out: Path) -> dict[tuple[str, int], dict]:
    rows = []
    for path in sorted(out.rglob("*.parquet")):
        rows += pq.read_table(path).to_pylist()
    return {(r["scene_id"], r["timestamp_us"]): r for r in rows}


def _planes(record: dict, layers: int, size: int) -> np.ndarray:
    bits = np.unpackbits(np.frombuffer(record["map_bits"], np.uint8), bitorder="little")
    return bits[: layers * size * size].reshape(layers, size, size).astype(bool)


def _depth(record: dict) -> np.ndarray:
    png = np.frombuffer(record["depth_u16"], np.uint8)
    return cv2.imdecode(png, cv2.IMREAD_UNCHANGED).astype(np.float64) / 256.0


@pytest.fixture(scope="module")
def both(py123d_pair, small_record_config, tmp_path_factory):
    """(direct records, py123d records, manifest) of the same export."""
    nus, py = py123d_pair
    tmp = tmp_path_factory.mktemp("py123d_builds")
    direct = _build("nuscenes", nus, tmp / "direct", small_record_config)
    ours = _build(
        "py123d", py, tmp / "via", small_record_config, source_options={"sensor_root": nus}
    )
    assert not direct.errors and not ours.errors
    assert validate_dataset(tmp / "via") == []
    return _records(tmp / "direct"), _records(tmp / "via"), read_manifest(tmp / "via")


def test_the_py123d_build_has_every_record_of_the_direct_one(both):
    direct, via, manifest = both
    assert set(via) == set(direct) and len(via) == 26
    assert {r["dataset"] for r in via.values()} == {"py123d"}
    # The splits py123d filed the scenes under are the official ones the direct build uses.
    assert all(via[k]["split"] == direct[k]["split"] for k in via)
    assert {r["split"] for r in via.values()} == {"train", "val"}
    assert manifest.source.kind == "py123d"


def test_map_raster_depth_pose_and_agents_agree(both):
    direct, via, manifest = both
    layers, size = list(manifest.map_layers), manifest.dims["map_size"]
    inter, union = np.zeros(len(layers)), np.zeros(len(layers))
    for key, a in direct.items():
        b = via[key]
        pa_, pb = _planes(a, len(layers), size), _planes(b, len(layers), size)
        inter += (pa_ & pb).sum(axis=(1, 2))
        union += (pa_ | pb).sum(axis=(1, 2))
        da, db = _depth(a), _depth(b)
        both_valid = (da > 0) & (db > 0)
        rel = np.abs(da[both_valid] - db[both_valid]) / da[both_valid]
        assert both_valid.sum() > 1000 and (rel <= 0.01).mean() >= 0.99, key
        np.testing.assert_allclose(b["ego_pose"], a["ego_pose"], atol=1e-6)
        for name in ("camera_timestamp_us", "camera_size_original"):
            assert b[name] == a[name], name
        np.testing.assert_allclose(b["camera_intrinsics"], a["camera_intrinsics"], rtol=1e-6)
        np.testing.assert_allclose(b["camera_from_ego"], a["camera_from_ego"], atol=1e-6)
        ta = {x["track_id"]: x for x in a["agents"]}
        tb = {x["track_id"]: x for x in b["agents"]}
        assert set(ta) == set(tb), key
        for t in ta:
            for f in ("x_m", "y_m", "z_m", "length_m", "width_m", "yaw_rad"):
                assert abs(ta[t][f] - tb[t][f]) < 1e-4, (key, t, f)
            assert ta[t]["category"] == tb[t]["category"]
    iou = {name: i / u for name, i, u in zip(layers, inter, union) if u}
    # Measured: 1.0 for every layer but lane, 0.993 (py123d rebuilds connector outlines).
    assert all(v >= 0.98 for v in iou.values()), iou
    assert len(iou) >= 5


def test_labels_from_the_ego_track_agree_within_their_tolerances(both):
    """py123d keeps one ego state per sync row (2 Hz for nuScenes): the future agrees, the
    speed and steering, derivatives of the path, differ by what the coarser track loses
    (measured on this export: speed 0.33 m/s at most, 0.07 on average; steering 0.003 rad)."""
    direct, via, _ = both
    speed = [via[k]["speed_mps"] - a["speed_mps"] for k, a in direct.items()]
    steer = [via[k]["steer_rad"] - a["steer_rad"] for k, a in direct.items()]
    assert np.abs(speed).max() <= 0.5 and np.abs(speed).mean() <= 0.15
    assert np.abs(steer).max() <= 0.01
    for k, a in direct.items():
        b = via[k]
        fa = np.frombuffer(a["future_xyyaw"], np.float32).reshape(-1, 3)
        fb = np.frombuffer(b["future_xyyaw"], np.float32).reshape(-1, 3)
        valid = np.array(a["future_valid"]) & np.array(b["future_valid"])
        np.testing.assert_allclose(fb[valid, :2], fa[valid, :2], atol=0.05)


def test_a_camera_is_chosen_by_py123d_id_or_by_its_dataset_name(py123d_pair):
    nus, py = py123d_pair
    by_id = Py123dSource(py, camera="pcam_l0", sensor_root=nus)
    by_name = Py123dSource(py, camera="CAM_FRONT_LEFT", sensor_root=nus)
    name = by_id.scene_names()[0]
    a, b = by_id.load(name, with_map=False), by_name.load(name, with_map=False)
    assert a.frames[0].camera.channel == b.frames[0].camera.channel == "CAM_FRONT_LEFT"
    assert a.frames[0].camera.image_path == b.frames[0].camera.image_path
    with pytest.raises(ConfigError, match="'pcam_x9' is not a camera of"):
        Py123dSource(py, camera="pcam_x9", sensor_root=nus).load(name)


def _truncate_sync(log: Path, nus: Path) -> None:
    data = (log / "sync.arrow").read_bytes()
    (log / "sync.arrow").write_bytes(data[: len(data) // 2])


def _drop_a_sweep(log: Path, nus: Path) -> None:
    for path in sorted((nus / "samples" / "LIDAR_TOP").glob("*.pcd.bin")):
        if log.name in _scene_of_lidar(nus, path.name):
            path.unlink()
            return


def _scene_of_lidar(nus: Path, filename: str) -> str:
    import json

    version = nus / "v1.0-mini"
    samples = {s["token"]: s for s in json.loads((version / "sample.json").read_text())}
    scenes = {s["token"]: s["name"] for s in json.loads((version / "scene.json").read_text())}
    for sd in json.loads((version / "sample_data.json").read_text()):
        if sd["filename"].endswith(filename):
            return scenes[samples[sd["sample_token"]]["scene_token"]]
    return ""


def _binary_sweeps(log: Path, nus: Path) -> None:
    import pyarrow as pa

    path = log / "lidar.lidar_merged.arrow"
    table = pa.ipc.open_file(pa.memory_map(str(path))).read_all()
    k = table.column_names.index("lidar.lidar_merged.data")
    blobs = pa.array([b"\x00" * 8] * table.num_rows, pa.binary())
    table = table.set_column(k, pa.field("lidar.lidar_merged.data", pa.binary()), blobs)
    path.unlink()
    with pa.ipc.new_file(str(path), table.schema) as writer:
        writer.write_table(table)


BREAKS = {
    "sync table truncated": (_truncate_sync, r"sync\.arrow: not a readable Arrow IPC file"),
    "sweeps stored as bytes": (_binary_sweeps, r"sweeps stored as bytes .* are not read"),
    "sensor file missing": (_drop_a_sweep, r"LIDAR_TOP.*\.pcd\.bin: LiDAR file is missing"),
}


@pytest.mark.parametrize("what", sorted(BREAKS))
def test_bad_input_names_the_file_and_the_other_log_builds(
    what, py123d_pair, small_record_config, tmp_path
):
    import re

    nus0, py0 = py123d_pair
    nus, py = tmp_path / "nuscenes", tmp_path / "py123d"
    shutil.copytree(nus0, nus)
    shutil.copytree(py0, py)
    logs = sorted(py.glob("logs/*/*"))
    bad, good = logs[0], logs[1]
    breaks, message = BREAKS[what]
    breaks(bad, nus)
    result = _build(
        "py123d", py, tmp_path / "out", small_record_config, source_options={"sensor_root": nus}
    )
    assert [e["scene"] for e in result.errors] == [bad.name]
    assert re.search(message, result.errors[0]["reason"]), result.errors[0]
    assert {r["scene_id"] for r in _records(tmp_path / "out").values()} == {good.name}


def test_stated_traffic_lights_give_the_light_ahead(py123d_pair, tmp_path):
    """py123d's nuScenes logs state no lights (records say null); a log with
    traffic_light_detections (here: every lane red at every sync row, written as py123d
    writes the modality) gives red ahead wherever the ego is on a lane."""
    import msgspec
    import pyarrow as pa

    from nova_data.sources.py123d.arrow import ModalityFile

    nus, py0 = py123d_pair
    py = tmp_path / "py123d"
    shutil.copytree(py0, py)
    log = sorted(py.glob("logs/*/*"))[0]
    plain = Py123dSource(py, sensor_root=nus).load(log.name)
    assert {f.light_ahead for f in plain.frames} == {None}
    lanes = [
        str(i)
        for i, k in zip(plain.vector_map.elements.ids, plain.vector_map.elements.kinds)
        if k == 0
    ]
    sync = ModalityFile(log / "sync.arrow", "sync")
    n = sync.rows
    key = "traffic_light_detections"
    table = pa.table(
        {
            f"{key}.timestamp_us": sync.table.column("timestamp_us"),
            f"{key}.lane_id": pa.array([[int(x) for x in lanes]] * n, pa.list_(pa.int32())),
            f"{key}.status": pa.array([[2] * len(lanes)] * n, pa.list_(pa.uint8())),
        }
    ).replace_schema_metadata({b"metadata": msgspec.msgpack.encode({})})
    with pa.ipc.new_file(str(log / f"{key}.arrow"), table.schema) as w:
        w.write_table(table)
    raw = pa.ipc.open_file(pa.memory_map(str(log / "sync.arrow"))).read_all()
    raw = raw.append_column(key, pa.array(range(n), pa.int64()))
    (log / "sync.arrow").unlink()
    with pa.ipc.new_file(str(log / "sync.arrow"), raw.schema) as w:
        w.write_table(raw)
    lit = Py123dSource(py, sensor_root=nus).load(log.name)
    assert [f.light_ahead for f in lit.frames] == ["red"] * len(plain.frames)


def test_av2_through_py123d_agrees_with_our_av2_source(
    py123d_av2_pair, small_record_config, tmp_path
):
    """The town's AV2 log converted by py123d's AV2 converter and built by the py123d
    source, against our AV2 source on the same log. Measured: raster IoU 0.995 drivable,
    0.992 lane, 0.993 crossing, 0.954 divider (py123d keeps both lanes' copies of a
    shared painted boundary, we keep one: one-pixel lines differ along their length);
    depth, poses, camera, agents and the future equal. The ego box is py123d's Ford
    Fusion (2.127 m wide with mirrors, its own centre offset), ours the maker's 1.852 m."""
    av2, py = py123d_av2_pair
    direct = _build("av2", av2, tmp_path / "direct", small_record_config)
    via = _build(
        "py123d",
        py,
        tmp_path / "via",
        small_record_config,
        source_options={"sensor_root": av2 / "sensor"},
    )
    assert not direct.errors and not via.errors
    a, b = _records(tmp_path / "direct"), _records(tmp_path / "via")
    assert set(a) == set(b) and len(a) == 30
    manifest = read_manifest(tmp_path / "via")
    layers, size = list(manifest.map_layers), manifest.dims["map_size"]
    inter, union = np.zeros(len(layers)), np.zeros(len(layers))
    for key, ra in a.items():
        rb = b[key]
        pa_, pb = _planes(ra, len(layers), size), _planes(rb, len(layers), size)
        inter += (pa_ & pb).sum(axis=(1, 2))
        union += (pa_ | pb).sum(axis=(1, 2))
        da, db = _depth(ra), _depth(rb)
        np.testing.assert_array_equal(da, db)
        np.testing.assert_allclose(rb["ego_pose"], ra["ego_pose"], atol=1e-6)
        assert rb["camera_timestamp_us"] == ra["camera_timestamp_us"]
        np.testing.assert_allclose(rb["camera_from_ego"], ra["camera_from_ego"], atol=1e-6)
        assert sorted(x["track_id"] for x in ra["agents"]) == sorted(
            x["track_id"] for x in rb["agents"]
        )
        assert {x["category"] for x in ra["agents"]} == {x["category"] for x in rb["agents"]}
    iou = {name: i / u for name, i, u in zip(layers, inter, union) if u}
    assert all(iou[n] >= 0.98 for n in ("drivable_area", "lane", "ped_crossing")), iou
    assert iou["divider"] >= 0.9, iou
