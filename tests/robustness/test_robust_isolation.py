"""One bad scene, whatever it raises, is listed in the manifest and never stops the rest."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nova_data.build import BuildConfig, build_shards

VERSION = "v1.0-mini"
SCENES = ("scene-0061", "scene-0103", "scene-0553")


def _build(root, out, record, workers=1, on_error="skip"):
    return build_shards(
        BuildConfig(
            out=out,
            source="nuscenes",
            root=root,
            record=record,
            workers=workers,
            on_error=on_error,
            max_error_rate=0.5,
        )
    )


def _damage_can(root, scene):
    # An object where the CAN expansion has a list: a TypeError deep in the CAN reader.
    (root / "can_bus" / f"{scene}_steeranglefeedback.json").write_text('{"utime": 1}')


@pytest.mark.parametrize("workers", [1, 2])
def test_a_bad_can_file_fails_its_scene_only(nus3, small_record_config, tmp_path, workers):
    _damage_can(nus3, SCENES[1])
    result = _build(nus3, tmp_path / "out", small_record_config, workers)
    (error,) = result.errors
    assert error["scene"] == SCENES[1] and error["error_type"] == "SourceError"
    assert f"{SCENES[1]}_steeranglefeedback.json" in error["reason"]
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    converted = {e["episode_id"].split("/")[-1] for e in manifest["episodes"]}
    assert converted == {SCENES[0], SCENES[2]} and result.records > 0


def test_a_raw_exception_in_one_scene_is_listed_and_the_others_convert(
    nus3, small_record_config, tmp_path, monkeypatch
):
    """Whatever a scene raises (here a bug's RuntimeError while loading it) is recorded."""
    from nova_data.sources.nuscenes.source import NuScenesSource

    real = NuScenesSource.load

    def load(self, name, **kwargs):
        if name == SCENES[1]:
            raise RuntimeError("simulated bug")
        return real(self, name, **kwargs)

    monkeypatch.setattr(NuScenesSource, "load", load)
    result = _build(nus3, tmp_path / "out", small_record_config)
    (error,) = result.errors
    assert error["scene"] == SCENES[1] and error["error_type"] == "RuntimeError"
    assert error["at"] == "loading the scene"
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["errors"] == result.errors
    converted = {e["episode_id"].split("/")[-1] for e in manifest["episodes"]}
    assert converted == {SCENES[0], SCENES[2]} and result.records > 0
    assert not result.failed  # 1 of 3 is within --max-error-rate 0.5


def test_on_error_fail_still_writes_the_others_and_fails(nus3, small_record_config, tmp_path):
    _damage_can(nus3, SCENES[0])
    result = _build(nus3, tmp_path / "out", small_record_config, on_error="fail")
    assert result.failed and [e["scene"] for e in result.errors] == [SCENES[0]]
    assert (tmp_path / "out" / "manifest.json").is_file()


def test_a_frame_level_failure_names_the_frame_token_and_its_files(
    nus3, small_record_config, tmp_path, monkeypatch
):
    """A raw exception while one frame's record is built names that frame."""
    import nova_data.records as records

    real = records.frame_features
    calls = {"n": 0}

    def failing(frame, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise ZeroDivisionError("simulated")
        return real(frame, *args, **kwargs)

    monkeypatch.setattr(records, "frame_features", failing)
    result = _build(nus3, tmp_path / "out", small_record_config)
    (error,) = result.errors
    assert error["error_type"] == "ZeroDivisionError"
    assert error["at"].startswith("frame 2 (token ") and ".pcd.bin" in error["at"]


def test_a_lidar_sweep_with_no_point_in_the_image_converts(nus3, small_record_config, tmp_path):
    """Every point moved behind the camera (as many as before): no depth, nothing raises."""
    rows = json.loads((nus3 / VERSION / "sample_data.json").read_text())
    key = next(r for r in rows if r["is_key_frame"] and r["filename"].endswith(".pcd.bin"))
    points = np.fromfile(nus3 / key["filename"], np.float32).reshape(-1, 5).copy()
    points[:, :3] = [-50.0, 0.0, 0.0]  # behind the ego: in no camera's view
    (nus3 / key["filename"]).write_bytes(points.tobytes())
    result = _build(nus3, tmp_path / "out", small_record_config)
    assert not result.errors and result.records > 0


def test_a_sweep_cut_to_a_few_points_fails_its_scene_naming_the_file(
    nus3, small_record_config, tmp_path
):
    """A file cut to a whole number of points reads without error: its scene's sweeps
    tell (under a quarter of the median), and only that scene fails."""
    rows = json.loads((nus3 / VERSION / "sample_data.json").read_text())
    key = next(r for r in rows if r["is_key_frame"] and r["filename"].endswith(".pcd.bin"))
    path = nus3 / key["filename"]
    path.write_bytes(path.read_bytes()[: 20 * 100])  # 100 points of thousands
    result = _build(nus3, tmp_path / "out", small_record_config)
    (err,) = result.errors
    assert key["filename"].split("/")[-1] in err["reason"] and "median" in err["reason"]
    assert result.records > 0  # the other scenes converted
