"""build-shards: shards, manifest, determinism, resume, validate, errors."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.build import BuildConfig, build_shards
from nova_data.contract import load_contract, table_to_records
from nova_data.reading.check import validate_dataset
from nova_data.town.config import DRIVE_REVISION
from tests.build_helpers import BUILD, kill_after_first_scene_then_resume
from tests.build_helpers import tree_digest as _digest


def test_shards_manifest_and_layout(built_dataset):
    manifest = json.loads((built_dataset / "manifest.json").read_text())
    assert manifest["schema_version"] == 4 and len(manifest["shards"]) == 1
    for shard in manifest["shards"]:
        split, name = shard["path"].split("/")
        assert split == shard["split"] == "train" and name == "shard-00000.parquet"
        assert (
            shard["scenes"] == ["scene-0061", "scene-0103", "scene-0553"]
            and len(shard["logs"]) == 3
        )
        pf = pq.ParquetFile(built_dataset / shard["path"])
        assert pf.metadata.num_rows == shard["rows"] == 21 and pf.metadata.num_row_groups == 7
        cols = {
            pf.metadata.row_group(0).column(i).path_in_schema: pf.metadata.row_group(0)
            .column(i)
            .compression
            for i in range(pf.metadata.num_columns)
        }
        assert cols["camera_jpeg"] == "UNCOMPRESSED" and cols["depth_u16"] == "UNCOMPRESSED"
        assert cols["map_bits"] == "ZSTD"
    assert manifest["splits"]["train"] and manifest["errors"] == []
    assert manifest["normalisation"]["records"] == 21
    assert validate_dataset(built_dataset) == []


def test_parquet_round_trip_gives_back_the_record(
    built_dataset, nuscenes_root3, small_record_config
):
    from nova_data.records import scene_records
    from nova_data.sources.nuscenes.source import NuScenesSource

    scene = NuScenesSource(nuscenes_root3, "v1.0-mini").load("scene-0103")
    fresh = scene_records(scene, small_record_config, split="train")
    manifest = json.loads((built_dataset / "manifest.json").read_text())
    (shard,) = manifest["shards"]
    table = pq.read_table(built_dataset / shard["path"])
    back = [
        r
        for r in table_to_records(
            table, load_contract(small_record_config.contract_version), small_record_config.dims
        )
        if r["scene_id"] == "scene-0103"
    ]
    assert len(back) == len(fresh)
    for a, b in zip(fresh, back):
        for key, value in a.items():
            if isinstance(value, np.ndarray):
                assert np.array_equal(np.asarray(b[key]), value), key
            elif key == "agents":
                assert [r["track_id"] for r in b[key]] == [r["track_id"] for r in value]
            elif isinstance(value, float | np.floating):
                assert float(b[key]) == pytest.approx(float(value), rel=1e-6), key
            else:
                assert b[key] == value, key


def test_same_bytes_for_one_and_two_workers_and_rerun_does_nothing(
    nuscenes_root3, small_record_config, tmp_path
):
    def build(out, workers):
        return build_shards(
            BuildConfig(
                out=out,
                source="nuscenes",
                root=nuscenes_root3,
                workers=workers,
                record=small_record_config,
                scenes=("scene-0061", "scene-0553"),
            )
        )

    build(tmp_path / "a", 1)
    build(tmp_path / "b", 2)
    assert _digest(tmp_path / "a") == _digest(tmp_path / "b")
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "a").rglob("*") if p.is_file()}
    again = build(tmp_path / "a", 1)
    assert again.skipped_done == 2
    assert before == {p: p.stat().st_mtime_ns for p in (tmp_path / "a").rglob("*") if p.is_file()}


def test_validate_catches_a_flipped_byte_and_a_missing_shard(built_dataset, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(built_dataset, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    (only,) = manifest["shards"]
    first = only["path"]
    second = "train/shard-00001.parquet"  # listed below as a second shard, then removed
    shutil.copy(copy / first, copy / second)
    manifest["shards"].append(dict(only, path=second))
    (copy / "manifest.json").write_text(json.dumps(manifest))
    raw = bytearray((copy / first).read_bytes())
    raw[len(raw) // 2] ^= 0x01
    (copy / first).write_bytes(bytes(raw))
    (copy / second).unlink()
    problems = validate_dataset(copy)
    assert any(first in p and "sha256" in p for p in problems)
    assert any(second in p and "missing" in p for p in problems)
    result = CliRunner().invoke(cli, ["validate", str(copy)])
    assert result.exit_code == 1


def test_a_bad_scene_is_reported_and_the_rest_goes_on(
    nuscenes_root3, small_record_config, tmp_path
):
    root = tmp_path / "nus"
    shutil.copytree(nuscenes_root3, root)
    rows = json.loads((root / "v1.0-mini" / "sample_data.json").read_text())
    victim = next(r for r in rows if r["is_key_frame"] and r["filename"].endswith(".pcd.bin"))
    (root / victim["filename"]).write_bytes(b"\x00" * 13)
    cfg = BuildConfig(
        out=tmp_path / "out",
        source="nuscenes",
        root=root,
        record=small_record_config,
        max_error_rate=0.5,
    )
    result = build_shards(cfg)
    assert len(result.errors) == 1 and "truncated" in result.errors[0]["reason"]
    # The two scenes left are in mini_val and mini_train (official splits): two shards.
    assert result.shards == 2 and result.records == 14 and not result.failed
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["errors"][0]["scene"] == result.errors[0]["scene"]
    # Fixing the input and rerunning retries the failed scene only.
    shutil.copy(nuscenes_root3 / victim["filename"], root / victim["filename"])
    fixed = build_shards(cfg)
    assert not fixed.errors and fixed.records == 21 and fixed.skipped_done == 2
    assert validate_dataset(tmp_path / "out") == []  # no stale shard left behind
    (root / victim["filename"]).write_bytes(b"\x00" * 13)
    strict = build_shards(
        BuildConfig(
            out=tmp_path / "out2",
            source="nuscenes",
            root=root,
            record=small_record_config,
            on_error="fail",
        )
    )
    assert strict.failed


def test_killed_build_resumes_to_identical_output(nuscenes_root3, tmp_path):
    args = [
        "--source",
        "nuscenes",
        "--root",
        str(nuscenes_root3),
        "--workers",
        "1",
        "--val-fraction",
        "0",
    ]
    whole = subprocess.run(
        [*BUILD, "--out", str(tmp_path / "whole"), *args], capture_output=True, text=True
    )
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / "killed"
    command = [*BUILD, "--out", str(out), *args]
    resumed = kill_after_first_scene_then_resume(command, out / ".state", out / "manifest.json")
    assert resumed.returncode == 0, resumed.stderr
    assert "already done" in resumed.stdout
    assert _digest(out) == _digest(tmp_path / "whole")


def test_build_shards_cli_with_a_toml_config(nuscenes_root3, tmp_path):
    config = tmp_path / "build.toml"
    config.write_text(
        "[record]\nimage_size = [32, 32]\n[depth]\nwidth = 160\nheight = 90\n[map]\nsize_px = 32\n"
    )
    out = tmp_path / "ds"
    result = CliRunner().invoke(
        cli,
        [
            "build-shards",
            "--root",
            str(nuscenes_root3),
            "--out",
            str(out),
            "--scenes",
            "scene-0061",
            "--config",
            str(config),
            "--workers",
            "1",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "built 7 records in 1 shard(s)" in result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["dims"]["map_size"] == 32 and manifest["config"]["record"]["image_size"] == [
        32,
        32,
    ]
    bad = tmp_path / "bad.toml"
    bad.write_text("[depth]\nwidht = 3\n")
    result = CliRunner().invoke(
        cli,
        [
            "build-shards",
            "--root",
            str(nuscenes_root3),
            "--out",
            str(tmp_path / "x"),
            "--config",
            str(bad),
        ],
    )
    assert result.exit_code != 0 and "widht" in result.output


def test_inspect_draws_a_contact_sheet_per_frame(built_dataset, tmp_path):
    import cv2

    manifest = json.loads((built_dataset / "manifest.json").read_text())
    episode = manifest["episodes"][0]["episode_id"]
    out = tmp_path / "sheet.png"
    result = CliRunner().invoke(
        cli, ["inspect", str(built_dataset), "--episode", episode, "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    sheet = cv2.imread(str(out))
    assert sheet.shape[0] == 7 * (256 + 64) and sheet.shape[1] == 455 * 2 + 256 * 2
    assert sheet[:256].std() > 10  # not blank
    missing = CliRunner().invoke(
        cli, ["inspect", str(built_dataset), "--record", "nope", "--out", str(out)]
    )
    assert missing.exit_code != 0 and "nope" in missing.output


def test_mcap_mirror_reads_back_with_foxglove_schemas_and_losslessly(
    nuscenes_root3, small_record_config, tmp_path
):
    import base64

    import cv2
    from mcap.reader import make_reader

    from nova_data import ShardDataset

    out = tmp_path / "both"
    build_shards(
        BuildConfig(
            out=out,
            source="nuscenes",
            root=nuscenes_root3,
            record=small_record_config,
            scenes=("scene-0103",),
            format="both",
        )
    )
    assert validate_dataset(out) == []
    (mcap_path,) = list(out.glob("*/*.mcap"))
    topics, schemas = {}, {}
    with open(mcap_path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():
            topics[channel.topic] = topics.get(channel.topic, 0) + 1
            if schema is not None:
                schemas[channel.topic] = schema.name
            if channel.topic == "/camera/image" and topics[channel.topic] == 1:
                msg = json.loads(message.data)
                img = cv2.imdecode(
                    np.frombuffer(base64.b64decode(msg["data"]), np.uint8), cv2.IMREAD_COLOR
                )
                assert img.shape == (64, 64, 3) and msg["format"] == "jpeg"
            if channel.topic == "/map" and topics[channel.topic] == 1:
                msg = json.loads(message.data)
                assert msg["column_count"] == 64 and len(base64.b64decode(msg["data"])) == 64 * 64
    assert topics["/nova/record"] == 7 and topics["/tf"] == 14
    assert (
        schemas["/camera/image"] == "foxglove.CompressedImage"
        and schemas["/map"] == "foxglove.Grid"
    )
    assert (
        schemas["/depth"] == "foxglove.RawImage" and schemas["/future"] == "foxglove.PosesInFrame"
    )
    pq_records = ShardDataset(out, transform=None)
    mcap_records = ShardDataset(out, transform=None, format="mcap")
    for i in range(len(pq_records)):
        a, b = pq_records[i], mcap_records[i]
        for key, value in a.items():
            assert (
                np.array_equal(value, b[key]) if isinstance(value, np.ndarray) else value == b[key]
            ), key


def test_duckdb_reads_the_shards_with_the_documented_columns(built_dataset):
    import duckdb

    glob = str(built_dataset / "*" / "*.parquet")
    rows = duckdb.sql(
        f"SELECT record_id, goal_prompt, speed_mps FROM read_parquet('{glob}') ORDER BY record_id"
    ).fetchall()
    assert len(rows) == 21 and rows[0][1].startswith("<goal> east=")


def test_hugging_face_datasets_loads_the_shards(built_dataset, tmp_path, monkeypatch):
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    import datasets

    files = sorted(str(p) for p in built_dataset.glob("*/*.parquet"))
    ds = datasets.load_dataset(
        "parquet", data_files=files, split="train", cache_dir=str(tmp_path / "hf")
    )
    assert ds.num_rows == 21 and "goal_token_ids" in ds.column_names
    assert ds[0]["goal_prompt"].startswith("<goal> east=")


def test_shards_are_sized_by_bytes(nuscenes_root3, small_record_config, tmp_path):
    result = build_shards(
        BuildConfig(
            out=tmp_path / "ds",
            source="nuscenes",
            root=nuscenes_root3,
            record=small_record_config,
            max_shard_mb=0.05,
        )
    )
    manifest = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    assert result.shards == len(manifest["shards"]) > 1
    assert sum(s["rows"] for s in manifest["shards"]) == 21
    scenes = [scene for s in manifest["shards"] for scene in s["scenes"]]
    assert sorted(scenes) == ["scene-0061", "scene-0103", "scene-0553"]  # each scene in one shard
    assert validate_dataset(tmp_path / "ds") == []


def test_the_town_folder_names_every_town_option(tmp_path, monkeypatch):
    """A rebuild with other town options into the same output synthesises anew."""
    import nova_data.town.export.nuscenes_export as export

    made, towns = [], []

    def fake_export(root, town, seed, scenes, **kwargs):
        made.append((root.name, town.ego_drift_m, scenes))
        towns.append(town)
        (root / kwargs["version"]).mkdir(parents=True)

    monkeypatch.setattr(export, "export_nuscenes", fake_export)
    for options, sweeps in (
        ({"scenes": 2}, 0),
        ({"scenes": 3}, 0),
        ({"scenes": 3, "drift_m": 1.5}, 0),
        ({"scenes": 3, "drift_m": 1.5}, 0),  # reused
        ({"scenes": 3, "grid": (4, 4), "seed": 4}, 0),
        ({"scenes": 3, "three_way": "traffic_light"}, 0),
        ({"scenes": 3}, 2),
    ):
        cfg = BuildConfig(out=tmp_path / "out", source_options=options, sweeps=sweeps)
        root = cfg.spec.prepare(cfg.request(output=tmp_path / "out"))
        assert root == tmp_path / "out" / "_source" / made[-1][0]
    r = f"town-r{DRIVE_REVISION}"
    assert made == [
        (f"{r}-seed0-2x20s-keyframes", 0.0, 2),
        (f"{r}-seed0-3x20s-keyframes", 0.0, 3),
        (f"{r}-seed0-3x20s-drift1.5m-keyframes", 1.5, 3),
        (f"{r}-seed4-3x20s-grid4x4-keyframes", 0.0, 3),
        (f"{r}-seed0-3x20s-lights3way-keyframes", 0.0, 3),
        (f"{r}-seed0-3x20s", 0.0, 3),  # accumulating sweeps: their files are written
    ]
    assert [t.three_way_control for t in towns].count("traffic_light") == 1
    assert towns[4].three_way_control == "traffic_light"
    assert [t.lidar_sweep_files for t in towns] == [False] * 5 + [True]
    # The 4 x 4 grid has 24 roads to the default's 12: twice the moving traffic.
    default = towns[0]
    assert (towns[3].grid, towns[3].vehicles, towns[3].pedestrians) == (
        (4, 4),
        2 * default.vehicles,
        2 * default.pedestrians,
    )


@pytest.mark.parametrize(
    ("setting", "choices"),
    [
        ("source", "['nuscenes', 'waymo', 'waymo-e2e', 'av2', 'py123d', 'town']"),
        ("format", "['parquet', 'mcap', 'both']"),
        ("on_error", "['skip', 'fail']"),
        ("split_by", "['official', 'log-hash']"),
    ],
)
def test_a_choice_outside_its_declaration_is_refused_by_name(setting, choices, tmp_path):
    """Each choice is declared once, on its field (metadata "choices"), and checked there
    (config_check.check_declared); the command line offers the same tuples."""
    import re

    from nova_data.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape(f"{setting}: 'nope' is not one of {choices}")):
        BuildConfig(out=tmp_path, **{setting: "nope"})
    option = "--" + setting.replace("_", "-")
    params = {p.opts[0]: p for p in cli.get_command(None, "build-shards").params}
    assert str(list(params[option].type.choices)) == choices


def test_a_source_file_many_scenes_share_is_hashed_once_until_it_changes(tmp_path, monkeypatch):
    import hashlib
    import os
    import time

    from nova_data.build import scene_job

    calls = []
    real = scene_job.sha256_of
    monkeypatch.setattr(scene_job, "sha256_of", lambda p: calls.append(p) or real(p))
    monkeypatch.setattr(scene_job, "_HASHED", {})
    shard = tmp_path / "shard.tfrecord"
    shard.write_bytes(b"a" * 1000)
    first = scene_job._source_sha256(shard)
    assert (
        scene_job._source_sha256(shard) == first == (1000, hashlib.sha256(b"a" * 1000).hexdigest())
    )
    assert len(calls) == 1  # the second scene reuses the hash
    # The same size rewritten, even with its mtime put back: the stamp (ctime) changed.
    st = shard.stat()
    time.sleep(0.05)  # past the file system's coarse timestamp tick
    shard.write_bytes(b"b" * 1000)
    os.utime(shard, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert scene_job._source_sha256(shard) == (1000, hashlib.sha256(b"b" * 1000).hexdigest())
    assert len(calls) == 2
