"""Hostile input against the newer surfaces: export, score answers, the WOD-E2E
submission, caches and streams, templates, training and run folders, source paths.

Each case is one broken input and what must happen: a clear error naming the file, key or
record (never a raw traceback), the bad piece refused or isolated, nothing read outside its
root, no secret in a message.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.errors import ConfigError, ShardError, SourceError

VERSION = "v1.0-mini"


def _table(root: Path, name: str) -> list[dict]:
    return json.loads((root / VERSION / f"{name}.json").read_text())


def _write_table(root: Path, name: str, rows: list[dict]) -> None:
    (root / VERSION / f"{name}.json").write_text(json.dumps(rows))


def _build(root: Path, out: Path, record, **kw):
    from nova_data.build import BuildConfig, build_shards

    return build_shards(
        BuildConfig(out=out, source="nuscenes", root=root, record=record, max_error_rate=1.0, **kw)
    )


# ---- paths from data stay inside their root ---------------------------------------------


@pytest.mark.parametrize("how", ["dotdot", "absolute"])
def test_a_camera_file_outside_the_dataroot_fails_its_scene_and_is_never_read(
    how, nus3, small_record_config, tmp_path
):
    outside = tmp_path / "elsewhere.jpg"
    rows = _table(nus3, "sample_data")
    row = next(r for r in rows if r["is_key_frame"] and r["fileformat"] == "jpg")
    shutil.copy(nus3 / row["filename"], outside)  # a real JPEG: it would convert if read
    row["filename"] = "../elsewhere.jpg" if how == "dotdot" else str(outside)
    _write_table(nus3, "sample_data", rows)
    result = _build(nus3, tmp_path / "out", small_record_config)
    (err,) = result.errors
    assert f"sample_data {row['token']} filename" in err["reason"]
    assert "outside the dataroot" in err["reason"] and result.records > 0


def test_a_log_location_that_is_a_path_fails_its_scene(nus3, small_record_config, tmp_path):
    logs = _table(nus3, "log")
    logs[0]["location"] = "../../etc"
    _write_table(nus3, "log", logs)
    result = _build(nus3, tmp_path / "out", small_record_config)
    assert result.errors and all("not a plain name" in e["reason"] for e in result.errors)


def test_a_manifest_sha256_that_is_not_a_hash_is_refused_by_every_reader(dataset):
    from nova_data.reading.dataset import read_manifest

    manifest = json.loads((dataset / "manifest.json").read_text())
    manifest["shards"][0]["sha256"] = "../../x"
    (dataset / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ShardError, match="is not a sha256"):
        read_manifest(dataset)


def test_the_shard_cache_names_files_only_by_a_sha256(tmp_path):
    from nova_data.reading.shard_cache import ShardCache
    from nova_data.storage.store import Store

    cache = ShardCache(tmp_path / "cache")
    with pytest.raises(ShardError, match="not a sha256"):
        cache.fetch(Store(tmp_path), "train/shard-00000.parquet", "../../x", 10)
    for bad in (float("nan"), "lots", -1, True):
        with pytest.raises(ConfigError, match="cache_limit_bytes"):
            ShardCache(tmp_path / "c2", bad)


def test_an_export_marker_listing_a_file_outside_out_is_redone(dataset, tmp_path):
    from nova_data.export.config import ExportConfig
    from nova_data.export.run import export
    from nova_data.storage.done_markers import read_marker, write_marker
    from nova_data.storage.store import Store

    out = tmp_path / "exp"
    cfg = ExportConfig(shards=dataset, out=out, to="llava")
    export(cfg)
    marker = next((out / ".export").glob("train-*.done.json"))
    rel = str(marker.relative_to(out))
    doctored = read_marker(Store(out), rel, "")
    doctored["files"] = {"../../x": "0" * 64}  # a valid checksum, a file outside
    write_marker(Store(out), rel, doctored)
    (out / "train.json").unlink()
    result = export(cfg)
    assert result.parts_done >= 1 and (out / "train.json").is_file()


def test_export_out_may_not_be_the_shards(dataset):
    from nova_data.export.config import ExportConfig
    from nova_data.export.run import export

    with pytest.raises(ConfigError, match="apart from the shards"):
        export(ExportConfig(shards=dataset, out=dataset / "conv", to="llava"))


# ---- no secret in a message ----------------------------------------------------------


def test_a_uri_query_is_never_shown(tmp_path):
    secret = "s3cr3tK3y"
    uri = f"nope://bucket/ds?access_key={secret}"
    for args in (["build-shards", "--out", uri], ["validate", uri]):
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == 3, result.output
        assert secret not in result.output and "nope://bucket/ds" in result.output


# ---- one error path for every command -------------------------------------------------


def test_every_command_ends_a_project_error_with_one_line_and_its_code(dataset, tmp_path):
    bad = tmp_path / "t.json"
    bad.write_text("{not json")
    answers = tmp_path / "a.jsonl"
    answers.write_text('{"id": "x", "answer": "hi"}\n')
    cases = [
        (
            [
                "export",
                str(dataset),
                "--to",
                "llava",
                "--out",
                str(tmp_path / "e"),
                "--template",
                str(bad),
            ],
            3,
            "not valid JSON",
        ),
        (["export", str(dataset), "--to", "llava", "--out", str(dataset)], 3, "apart from"),
        (
            [
                "score",
                "--data",
                str(dataset),
                "--predictions",
                str(answers),
                "--template",
                str(bad),
                "--out",
                str(tmp_path / "s"),
            ],
            3,
            "not valid JSON",
        ),
        (["train", "--data", str(tmp_path), "--out", str(tmp_path / "r")], 5, "manifest"),
    ]
    for args, code, words in cases:
        result = CliRunner().invoke(cli, args)
        assert result.exit_code == code, (args, result.output)
        assert result.output.startswith("Error: ") and words in result.output, result.output
        assert "Traceback" not in result.output


# ---- numbers from outside: finite, in range, in their stored dtype --------------------


@pytest.mark.parametrize(
    "answer",
    [
        "Action: steer=+0.0100 rad, speed=" + "9" * 300 + ".00 m/s",
        "Action: steer=+0.0100 rad, speed=3.00 m/s\nWaypoints (m; x ahead, y left): "
        "(+" + "9" * 300 + ".00, +0.00)",
    ],
)
def test_an_answer_not_finite_in_float32_does_not_parse_and_says_why(answer):
    from nova_data.export.conversation import load_template, read_answer

    parsed, why = read_answer(load_template(), answer)
    assert parsed is None and "not finite in float32" in why


def test_a_submission_waypoint_beyond_float32_is_refused():
    from nova_data.drive.scoring.wod_e2e_submission import SubmissionMeta, encode_submission

    meta = SubmissionMeta.from_mapping(
        {
            "account_name": "a@b.c",
            "unique_method_name": "m",
            "authors": ["A"],
            "affiliation": "X",
            "uses_public_model_pretraining": False,
            "num_model_parameters": "1M",
        },
        "meta",
    )
    xy = np.zeros((20, 2))
    xy[3, 0] = 1e300
    with pytest.raises(ShardError, match="finite in float32"):
        encode_submission(meta, [("f-1", xy)])


def test_score_json_is_never_written_with_nan(tmp_path):
    from nova_data.drive.scoring.json_out import write_scores
    from nova_data.errors import NovaDataError

    with pytest.raises(NovaDataError, match=r"rows\.0\.spl is not a finite number"):
        write_scores(tmp_path / "t.json", {"rows": [{"spl": math.nan}]})
    assert not (tmp_path / "t.json").exists()


def test_absurd_calibrations_and_returns_fail_their_scene(nus3, small_record_config, tmp_path):
    cals = _table(nus3, "calibrated_sensor")
    cals[0]["translation"] = [1e300, 0.0, 0.0]
    _write_table(nus3, "calibrated_sensor", cals)
    rows = _table(nus3, "sample_data")
    key = [r for r in rows if r["is_key_frame"] and r["fileformat"] == "pcd"][-1]
    points = np.fromfile(nus3 / key["filename"], np.float32).reshape(-1, 5)
    points[:, :3] = 3e38
    (nus3 / key["filename"]).write_bytes(points.tobytes())
    result = _build(nus3, tmp_path / "out", small_record_config)
    reasons = " ".join(e["reason"] for e in result.errors)
    assert "beyond the limit of 100 m" in reasons or "MAX_MOUNT_M" in reasons
    assert "MAX_LIDAR_RANGE_M" in reasons


def test_wod_e2e_speeds_principal_points_and_scores_out_of_range_are_errors():
    from nova_data.geometry import SE3
    from nova_data.log_objects import CameraFrame, EgoPose, PlanLabels

    with pytest.raises(SourceError, match="speed_mps: 1e\\+30 is not a speed"):
        PlanLabels("s-1", speed_mps=1e30)
    with pytest.raises(SourceError, match="MAX_PLAN_OFFSET_M"):
        PlanLabels("s-1", future_xy=np.full((20, 2), 1e30))
    K = np.array([[1000.0, 0, 1e30], [0, 1000.0, 300.0], [0, 0, 1]])
    pose = EgoPose(0, SE3.identity())
    with pytest.raises(SourceError, match="principal point"):
        CameraFrame("FRONT", 0, K, 640, 480, SE3.identity(), pose, image_jpeg=b"x")


# ---- templates, recipes and runs checked before work starts ---------------------------


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"user": "{images}{nope}"}, "placeholder"),
        ({"system": 5}, "system is 5, not a string"),
        ({"image_token": None}, "image_token is None"),
        (
            {
                "numbers": {
                    "steer_rad": "e",
                    "speed_mps": ".2f",
                    "waypoint_m": "+.2f",
                    "past_speed_mps": ".1f",
                    "map_m": ".0f",
                }
            },
            "does not parse back",
        ),
        ({"map_phrases": {"lanes": "{n} lanes"}}, "map_phrases has no text for"),
        ({"map_text": "Map: {lanes} {nope}\n"}, "map_text placeholder"),
        ({"depth_max_m": 0}, "depth_max_m is 0"),
        ({"depth_max_m": "far"}, "depth_max_m is 'far'"),
        ({"map_colours": {}}, "map_colours"),
        ({"map_colours": {"lane": [300, 0, 0]}}, "map_colours.lane"),
    ],
)
def test_a_bad_template_is_refused_at_load_naming_the_key(change, words, tmp_path):
    from importlib import resources

    from nova_data.export.conversation import load_template

    base = json.loads(
        resources.files("nova_data.schemas").joinpath("conversation.v1.json").read_text()
    )
    path = tmp_path / "t.json"
    path.write_text(json.dumps({**base, **change}))
    with pytest.raises(ConfigError, match=words):
        load_template(path)


@pytest.mark.parametrize(
    ("settings", "words"),
    [({"lr": -1.0}, "optim.lr"), ({"lr": 1e6}, "optim.lr"), ({"seed": -1}, "run.seed")],
)
def test_training_settings_out_of_range_are_refused(settings, words, tmp_path):
    from nova_data.drive.model.train_config import TrainConfig

    with pytest.raises(ConfigError, match=words):
        TrainConfig.of(tmp_path, tmp_path / "r", **settings)


def test_an_unknown_device_is_a_config_error():
    from nova_data.drive.model.train import _device

    with pytest.raises(ConfigError, match=r"run\.device"):
        _device("tpu:0")


@pytest.mark.parametrize(
    "config",
    [
        "{not json",
        '{"train": {}}',
        '{"model": {"d_model": "wide"}}',
        '{"model": {"d_model": 30, "heads": 7}}',
    ],
)
def test_a_broken_run_folder_names_its_config(config, tmp_path):
    import torch

    from nova_data.drive.model.inference import Policy

    (tmp_path / "config.json").write_text(config)
    torch.save({"model": {}}, tmp_path / "checkpoint.pt")
    with pytest.raises(ConfigError, match=r"config\.json"):
        Policy.load(tmp_path)


def test_a_checkpoint_with_nan_weights_is_named(tmp_path):
    from dataclasses import asdict

    import torch

    from nova_data.drive.model.config import ModelConfig
    from nova_data.drive.model.inference import Policy
    from nova_data.drive.model.novadrive import NovaDrive

    model = NovaDrive(ModelConfig())
    state = model.state_dict()
    next(v for v in state.values() if v.is_floating_point()).fill_(float("nan"))
    (tmp_path / "config.json").write_text(json.dumps({"model": asdict(ModelConfig())}))
    torch.save({"model": state}, tmp_path / "checkpoint.pt")
    with pytest.raises(ConfigError, match="not finite"):
        Policy.load(tmp_path)


# ---- nothing lost silently from sources and caches ------------------------------------


def test_a_zero_byte_wod_e2e_shard_and_an_edited_index_cache(tmp_path, caplog):
    import logging

    from nova_data.sources.waymo_e2e.index import discover_shards, index_shards
    from nova_data.town.config import TownConfig
    from nova_data.town.export.wod_e2e_export import export_wod_e2e

    root = tmp_path / "e2e"
    export_wod_e2e(root, TownConfig(scene_duration_s=2.5), 3, 2, shards=2, image_scale=0.1)
    cache = tmp_path / "cache"
    whole = index_shards(root, cache)
    (npz,) = (cache / "wod-e2e").glob("*.npz")
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    cut = {k: (v[1:] if k != "crc32c" else v) for k, v in arrays.items()}
    np.savez(npz, **cut)  # well formed, one row fewer, the old checksum
    with caplog.at_level(logging.WARNING):
        again = index_shards(root, cache)
    assert "checksum" in caplog.text and len(again.offset) == len(whole.offset)
    shard = discover_shards(root)[0]
    shard.write_bytes(b"")
    with pytest.raises(SourceError, match="0 bytes"):
        index_shards(root, tmp_path / "cache2")


def test_a_frame_index_past_int32_is_an_error():
    from nova_data.sources.waymo_e2e.protos import split_frame_name

    with pytest.raises(SourceError, match="too large"):
        split_frame_name("ab12-" + "9" * 30, "shard x")


def test_a_nuscenes_index_without_its_file_list_is_rebuilt(nus3, small_record_config, tmp_path):
    cache = tmp_path / "cache"
    first = _build(nus3, tmp_path / "a", small_record_config, index_cache=cache)
    (index,) = (cache / "nuscenes-index").glob("*/index.json")
    meta = json.loads(index.read_text())
    del meta["files"]
    index.write_text(json.dumps(meta))
    again = _build(nus3, tmp_path / "b", small_record_config, index_cache=cache)
    assert not again.errors and again.records == first.records


def test_a_tfrecord_of_another_kind_fails_its_segment_naming_the_file(tmp_path):
    from nova_data.formats.protobuf_wire import Message
    from nova_data.formats.tfrecord import write_records
    from nova_data.sources.waymo.components import discover

    folder = tmp_path / "training"
    folder.mkdir()
    name = "1234_5678_000_9999_000"
    example = Message().message(1, Message().int(1, 7)).serialize()  # field 1 holds a varint
    write_records(folder / f"segment-{name}.tfrecord", [example])
    (seg,) = discover(tmp_path).values()
    with pytest.raises(SourceError, match=f"segment-{name}.tfrecord"):
        seg.v1_index()


def test_a_segment_found_twice_and_download_names_in_the_wild(tmp_path):
    from nova_data.sources.waymo.components import discover

    name = "1234_5678_000_9999_000"
    for folder in ("a", "b"):
        (tmp_path / "dup" / folder).mkdir(parents=True)
        (tmp_path / "dup" / folder / f"segment-{name}.tfrecord").write_bytes(b"")
    with pytest.raises(SourceError, match="found twice"):
        discover(tmp_path / "dup")
    wild = tmp_path / "wild"
    wild.mkdir()
    (wild / f"individual_files_validation_segment-{name}_with_camera_labels.tfrecord").write_bytes(
        b""
    )
    (wild / "4321_1_000_2_000.tfrecord").write_bytes(b"")
    found = discover(wild)
    assert set(found) == {name, "4321_1_000_2_000"} and found[name].split == "validation"


# ---- streams and resume ---------------------------------------------------------------


def test_a_resume_state_of_another_stream_or_with_bad_counts_is_refused(dataset, built):
    from nova_data.reading.dataset import ShardIterableDataset
    from nova_data.reading.mixture import ShardMixture

    one = ShardIterableDataset(dataset, split="train")
    other = ShardIterableDataset(dataset, split="val")
    state = one.state_dict(3)
    with pytest.raises(ConfigError, match="another stream"):
        other.load_state_dict(state)
    for key, value in (("consumed", -1), ("samples_seen", -5), ("epoch", "x")):
        bad = {k: v for k, v in state.items() if k != "stream"}
        if key == "samples_seen":
            bad.pop("consumed")
        bad[key] = value
        with pytest.raises(ConfigError, match=f"resume state: {key}"):
            one.load_state_dict(bad)
    with pytest.raises(ConfigError, match="consumed"):
        one.load_state_dict({**state, "consumed": 10**9})
    one.load_state_dict(state)  # its own state resumes
    for weights in ([float("nan"), 1.0], ["a", 1.0], [1e308, 1e308]):
        if weights == [1e308, 1e308]:
            mix = ShardMixture([one, other], weights)
            assert np.allclose(mix.weights, [0.5, 0.5])
            continue
        with pytest.raises(ConfigError, match="weights"):
            ShardMixture([one, other], weights)


def test_validate_reports_shard_entries_that_are_not_objects(dataset):
    from nova_data.reading.check import validate_dataset

    manifest = json.loads((dataset / "manifest.json").read_text())
    manifest["shards"].append("train/shard-00009.parquet")
    (dataset / "manifest.json").write_text(json.dumps(manifest))
    assert any("not an object" in p for p in validate_dataset(dataset, records=False))


def test_validate_sources_tells_a_changed_source_file(nus3, small_record_config, tmp_path):
    from nova_data.reading.check import validate_sources

    out = tmp_path / "out"
    assert not _build(nus3, out, small_record_config).errors
    assert validate_sources(out) == []
    rows = _table(nus3, "sample_data")
    key = next(r for r in rows if r["is_key_frame"] and r["fileformat"] == "pcd")
    raw = bytearray((nus3 / key["filename"]).read_bytes())
    raw[40] ^= 1
    (nus3 / key["filename"]).write_bytes(bytes(raw))
    (problem,) = validate_sources(out)
    assert key["filename"] in problem and "changed since the build" in problem
