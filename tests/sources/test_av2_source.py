"""``build-shards --source av2`` on the town's AV2 export: valid records end to end, held
to the av2 package (the image av2 matches to each sweep, the camera model, the poses), the
shared ``--camera``, and bad input (a missing column, a truncated table, a calibration
without the camera, poses out of order, a map archive that is not JSON): each error
names the file, and the other log is built."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pyarrow.compute as pc
import pyarrow.feather as feather
import pyarrow.parquet as pq
import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.errors import ConfigError, SourceError
from nova_data.geometry import SE3
from nova_data.reading.check import validate_dataset
from nova_data.sources.av2.layout import find_logs
from nova_data.sources.av2.source import AV2Source
from nova_data.sources.av2.tables import read_calibration
from tests.devkit_run import run_venv_script
from tests.paths import AV2_SCRIPTS


def _build(root: Path, out: Path, record, **kw):
    return build_shards(BuildConfig(out=out, source="av2", root=root, record=record, **kw))


def _records(out: Path) -> list[dict]:
    rows = []
    for path in sorted(out.rglob("*.parquet")):
        cols = ["record_id", "log_id", "split", "dataset", "timestamp_us", "camera_timestamp_us"]
        cols += ["camera_intrinsics", "camera_size_original", "camera_from_ego", "ego_pose"]
        cols += ["depth_available", "agents_available", "map_available", "agents"]
        rows += pq.read_table(path, columns=cols).to_pylist()
    return rows


@pytest.fixture(scope="module")
def av2_build(av2_root, small_record_config, tmp_path_factory):
    out = tmp_path_factory.mktemp("av2_build") / "out"
    result = _build(av2_root, out, small_record_config)
    return result, out


def test_the_town_export_builds_valid_records_end_to_end(av2_root, av2_build):
    result, out = av2_build
    logs = find_logs(av2_root)
    assert not result.errors and result.records == sum(len(x.sweep_times_ns()) for x in logs)
    assert validate_dataset(out) == []
    rows = _records(out)
    assert {r["dataset"] for r in rows} == {"av2"} and {r["split"] for r in rows} == {"val"}
    assert {r["log_id"] for r in rows} == {x.log_id for x in logs}
    assert all(r["depth_available"] and r["map_available"] and r["agents_available"] for r in rows)
    assert sum(len(r["agents"]) for r in rows) > 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["source"]["kind"] == "av2" and manifest["schema_version"] == 4
    assert {e["split_from"] for e in manifest["episodes"]} == {"av2:val"}


def test_records_agree_with_the_av2_package(av2_root, av2_build, tmp_path):
    _, out = av2_build
    log = find_logs(av2_root)[0]
    np.save(tmp_path / "query.npy", np.zeros((1, 2)))
    sweep = log.sweep_path(int(log.sweep_times_ns()[0]))
    query = tmp_path / "query.npy"
    run_venv_script(
        "NOVA_AV2_PYTHON", AV2_SCRIPTS / "check_av2.py", log.path, sweep, query, tmp_path
    )
    a = dict(np.load(tmp_path / "arrays.npz"))
    rows = [r for r in _records(out) if r["log_id"] == log.log_id]
    rows.sort(key=lambda r: r["timestamp_us"])
    # The image each record holds is the one av2's SynchronizationDB matches to its sweep.
    matched = dict(zip(a["sync_sweep_ns"].tolist(), a["sync_image_ns"].tolist()))
    assert len(rows) == len(matched) and all(v > 0 for v in matched.values())
    for r in rows:
        assert r["camera_timestamp_us"] * 1000 == matched[r["timestamp_us"] * 1000]
    # Intrinsics: av2's K scaled to the record's image (pixel centres about the corner).
    K = a["K_ring_front_center"]
    w, h = a["size_ring_front_center"]
    got = np.array(rows[0]["camera_intrinsics"]).reshape(3, 3)
    assert rows[0]["camera_size_original"] == [w, h]
    sx, sy = got[0, 0] / K[0, 0], got[1, 1] / K[1, 1]
    np.testing.assert_allclose(got[0, 2], (K[0, 2] + 0.5) * sx - 0.5, atol=1e-3)
    np.testing.assert_allclose(got[1, 2], (K[1, 2] + 0.5) * sy - 0.5, atol=1e-3)
    dims = json.loads((out / "manifest.json").read_text())["dims"]
    want = [dims["image_width"] / w, dims["image_height"] / h]
    np.testing.assert_allclose([sx, sy], want, rtol=1e-6)
    # camera_from_ego is the inverse of av2's ego_SE3_cam; the ego pose av2's at the sweep.
    k = a["calib_names"].tolist().index("ring_front_center")
    cam_from_ego = SE3(a["calib_R"][k], a["calib_t"][k]).inverse()
    stamps = a["pose_ts"].tolist()
    for r in rows:
        t = np.array(r["camera_from_ego"][:3])
        np.testing.assert_allclose(t, cam_from_ego.translation, atol=1e-5)
        q = np.array(r["camera_from_ego"][3:])
        assert abs(abs(float(np.dot(q, cam_from_ego.quaternion))) - 1) < 1e-6
        i = stamps.index(r["timestamp_us"] * 1000)
        np.testing.assert_allclose(r["ego_pose"][:3], a["pose_t"][i], atol=1e-6)
        q = SE3(a["pose_R"][i], a["pose_t"][i]).quaternion
        assert abs(abs(float(np.dot(r["ego_pose"][3:], q))) - 1) < 1e-9


def test_a_camera_that_is_not_a_ring_camera_is_refused(av2_root):
    with pytest.raises(ConfigError, match="not an AV2 ring camera"):
        AV2Source(av2_root, camera="stereo_front_left")
    source = AV2Source(av2_root, camera="ring_side_left")  # calibrated, not rendered
    name = source.scene_names()[0]
    with pytest.raises(SourceError, match="no sensors/cameras/ring_side_left images"):
        source.load(name)


def _break_feather_column(path: Path) -> None:
    table = feather.read_table(path)
    feather.write_feather(table.drop_columns(["intensity"]), path)


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _drop_camera(path: Path) -> None:
    table = feather.read_table(path)
    keep = pc.not_equal(table["sensor_name"], "ring_front_center")
    feather.write_feather(table.filter(keep), path)


def _shuffle_poses(path: Path) -> None:
    table = feather.read_table(path)
    order = list(range(table.num_rows))
    order[5], order[6] = order[6], order[5]
    feather.write_feather(table.take(order), path)


def _not_json(path: Path) -> None:
    path.write_text("{ lane_segments: [")


BREAKS = {
    "sweep without a column": (
        lambda log: _break_feather_column(log.sweep_path(int(log.sweep_times_ns()[3]))),
        r"sensors/lidar/\d+\.feather: no column 'intensity'",
    ),
    "truncated pose table": (
        lambda log: _truncate(log.path / "city_SE3_egovehicle.feather"),
        r"city_SE3_egovehicle\.feather: not a readable Feather file",
    ),
    "calibration without the camera": (
        lambda log: _drop_camera(log.path / "calibration" / "egovehicle_SE3_sensor.feather"),
        r"egovehicle_SE3_sensor\.feather: no ring_front_center row",
    ),
    "poses out of order": (
        lambda log: _shuffle_poses(log.path / "city_SE3_egovehicle.feather"),
        r"city_SE3_egovehicle\.feather: poses out of time order: row 6",
    ),
    "map archive not JSON": (
        lambda log: _not_json(log.map_path),
        r"log_map_archive_.*\.json: not an AV2 map",
    ),
}


@pytest.mark.parametrize("what", sorted(BREAKS))
def test_bad_input_names_the_file_and_the_other_log_builds(
    what, av2_root, small_record_config, tmp_path
):
    root = tmp_path / "av2"
    shutil.copytree(av2_root, root)
    bad, good = find_logs(root)
    breaks, message = BREAKS[what]
    breaks(bad)
    result = _build(root, tmp_path / "out", small_record_config)
    assert [e["scene"] for e in result.errors] == [bad.log_id]
    assert re.search(message, result.errors[0]["reason"]), result.errors[0]
    rows = _records(tmp_path / "out")
    assert rows and {r["log_id"] for r in rows} == {good.log_id}
    assert validate_dataset(tmp_path / "out") == []


def test_synth_all_ring_cameras_into_the_test_split_then_build_a_side_camera(tmp_path):
    """The commands a user runs: ``synth --format av2 --cameras all --av2-split test``,
    then ``build-shards --source av2 --camera ring_side_left``; test logs carry no
    annotations, so the records say no agents were labelled."""
    from click.testing import CliRunner
    from nova_data_cli.main import cli

    root, out = tmp_path / "av2", tmp_path / "out"
    synth = ["synth", "--format", "av2", "--out", str(root), "--scenes", "1", "--duration", "2"]
    synth += ["--image-size", "160x121", "--cameras", "all", "--av2-split", "test"]
    synth += ["--workers", "1"]
    done = CliRunner().invoke(cli, synth)
    assert done.exit_code == 0, done.output
    (log,) = find_logs(root)
    cams = sorted(p.name for p in (log.path / "sensors" / "cameras").iterdir())
    assert len(cams) == 9 and {"ring_front_center", "stereo_front_left"} <= set(cams)
    assert log.split == "test"
    assert not (log.path / "annotations.feather").exists()
    build = ["build-shards", "--source", "av2", "--root", str(root), "--out", str(out)]
    done = CliRunner().invoke(cli, [*build, "--camera", "ring_side_left", "--workers", "1"])
    assert done.exit_code == 0, done.output
    rows = _records(out)
    assert rows and {r["split"] for r in rows} == {"test"}
    assert not any(r["agents_available"] or r["agents"] for r in rows)
    side = read_calibration(log.path / "calibration" / "egovehicle_SE3_sensor.feather")
    want = side["ring_side_left"].inverse().translation
    np.testing.assert_allclose(rows[0]["camera_from_ego"][:3], want, atol=1e-5)
    assert rows[0]["camera_size_original"] == [160, 121]


def test_av2_records_read_back_and_mix_with_nuscenes_records(av2_build, built_dataset):
    """The Dataset reads them as any other source's, and, their ``dataset`` value being
    one more allowed value of the same contract version, a mixture takes them beside a
    nuScenes build."""
    import torch

    from nova_data import ShardDataset, ShardIterableDataset, ShardMixture

    _, out = av2_build
    sample = ShardDataset(out)[3]
    assert sample["image"].dtype == torch.uint8 and sample["image"].shape[0] == 3
    assert sample["map"].any() and sample["depth_tokens"].shape == (16, 16)
    streams = [ShardIterableDataset(p, columns=["record_id"], seed=1) for p in (out, built_dataset)]
    ids = [s["record_id"] for s in ShardMixture(streams, weights=[1, 1], seed=2)]
    assert {i.split("/")[0] for i in ids} == {"av2", "nuscenes"}
