"""build-shards --map-vectors end to end: the option and its TOML table, contract v5 with
the vector dims, the datasets' padded tensors, agreement with the record's own raster;
without the option the build is the v4 build it was."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
from click.testing import CliRunner
from nova_data_cli.main import cli

from nova_data.build import BuildConfig, build_shards
from nova_data.contract import METADATA_DIMS_KEY, METADATA_VERSION_KEY
from nova_data.features.map_raster import MapRasterConfig
from nova_data.features.map_vectors_draw import RASTER_LAYER_CLASSES, vector_masks
from nova_data.reading.dataset import ShardDataset, collate


def test_the_build_writes_contract_v5_with_the_vector_dims(vector_build):
    manifest = json.loads((vector_build / "manifest.json").read_text())
    assert manifest["schema_version"] == 5
    vec = manifest["config"]["record"]["map_vectors"]
    assert vec["enabled"] and vec["points"] == 12 and vec["range_x_m"] == 25.0
    shard = vector_build / manifest["shards"][0]["path"]
    meta = pq.read_schema(shard).metadata
    assert meta[METADATA_VERSION_KEY] == b"5"
    dims = json.loads(meta[METADATA_DIMS_KEY])
    assert (
        dims["map_vec_points"] == 12 and dims["map_vec_elements"] == 40 + 24 + 16 + 24 + 12 * 2 + 8
    )
    result = CliRunner().invoke(cli, ["validate", str(vector_build)])
    assert result.exit_code == 0, result.output


def test_the_datasets_give_padded_vectors_with_masks(vector_build):
    ds = ShardDataset(vector_build)
    batch = collate([ds[i] for i in range(3)])
    e = 40 + 24 + 16 + 24 + 12 * 2 + 8
    assert tuple(batch["map_vec_points"].shape) == (3, e, 12, 2)
    assert tuple(batch["map_vec_valid"].shape) == (3, e) and batch["map_vec_valid"].any()
    assert tuple(batch["map_vec_successors"].shape) == (3, e, 4)
    assert str(batch["map_vec_class"].dtype) == "torch.int8"
    pad = ~batch["map_vec_valid"]
    assert (batch["map_vec_points"][pad] == 0).all() and (batch["map_vec_class"][pad] == -1).all()


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = (a | b).sum()
    return float((a & b).sum() / union) if union else 1.0


def test_the_vectors_drawn_agree_with_the_records_raster(vector_build):
    cfg = MapRasterConfig()
    layers = list(cfg.layers)
    ds = ShardDataset(vector_build, transform=None)
    # Compare where both windows see the map: |y| <= 13 m (the vectors' 15 m less a
    # lane's half width), |x| <= 25 m (the raster's).
    cols = np.abs(cfg.radius_m - (np.arange(cfg.size_px) + 1) * cfg.resolution_m) <= 13.0
    ious: dict[str, list[float]] = {k: [] for k in RASTER_LAYER_CLASSES}
    for i in range(len(ds)):
        r = ds[i]
        drawn = vector_masks(r["map_vec_points"], r["map_vec_valid"], r["map_vec_class"], cfg)
        for layer, mask in drawn.items():
            raster = r["map_bits"][layers.index(layer)][:, cols]
            if raster.any() or mask[:, cols].any():
                ious[layer].append(_iou(mask[:, cols], raster))
    mean = {k: float(np.mean(v)) for k, v in ious.items() if v}
    print("vectors vs raster, mean IoU per layer:", {k: round(v, 3) for k, v in mean.items()})
    assert mean["lane"] > 0.8 and mean["ped_crossing"] > 0.85, mean
    # Twelve points evenly spaced along a stop line's 0.5 m x 4 m outline cut its corners
    # (map-vectors.md gives the figures at the default 20 points).
    assert mean["divider"] > 0.9 and mean["stop_line"] > 0.6, mean


def test_without_the_option_the_build_is_contract_v4_with_no_vector_column(
    nuscenes_root, tmp_path, small_record_config
):
    cfg = BuildConfig(root=nuscenes_root, out=tmp_path / "o", record=small_record_config)
    assert cfg.record.contract_version == 4 and "map_vectors" not in cfg.content()["record"]
    assert not build_shards(cfg).failed
    manifest = json.loads((tmp_path / "o" / "manifest.json").read_text())
    assert manifest["schema_version"] == 4
    names = pq.read_schema(tmp_path / "o" / manifest["shards"][0]["path"]).names
    assert not [n for n in names if n.startswith("map_vec")]


def test_the_mcap_mirror_shows_the_vectors_as_scene_entities(nuscenes_root, tmp_path):
    import jsonschema
    from mcap.reader import make_reader

    from nova_data.sinks.foxglove_schemas import OPTIONAL_SCHEMAS

    out = tmp_path / "both"
    cfg = BuildConfig(root=nuscenes_root, out=out, map_vectors=True, format="both", workers=1)
    assert not build_shards(cfg).failed
    records = ShardDataset(out, transform=None)
    (path,) = sorted(out.glob("*/*.mcap"))
    scenes = []
    with open(path, "rb") as fh:
        for schema, _, message in make_reader(fh).iter_messages(topics=["/map/vectors"]):
            assert schema.name == "foxglove.SceneUpdate"
            scenes.append(json.loads(message.data))
    assert len(scenes) == len(records) > 0
    for scene, k in zip(scenes, range(len(records))):
        jsonschema.validate(scene, OPTIONAL_SCHEMAS["foxglove.SceneUpdate"])
        rec = records[k]
        lanes = next(e for e in scene["entities"] if e["id"] == "map_vec/lane_centerline")
        assert lanes["frame_id"] == "ego" and lanes["frame_locked"]
        want = rec["map_vec_points"][rec["map_vec_valid"] & (rec["map_vec_class"] == 0)]
        got = np.array([[(p["x"], p["y"]) for p in line["points"]] for line in lanes["lines"]])
        np.testing.assert_allclose(got, want, atol=1e-6)


def test_mirrors_without_vectors_register_no_scene_schema(
    nuscenes_root, small_record_config, tmp_path
):
    from mcap.reader import make_reader

    out = tmp_path / "plain"
    cfg = BuildConfig(root=nuscenes_root, out=out, record=small_record_config, format="mcap")
    assert not build_shards(cfg).failed
    (path,) = sorted(out.glob("*/*.mcap"))
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    names = {s.name for s in summary.schemas.values()}
    assert "foxglove.Grid" in names and "foxglove.SceneUpdate" not in names
    assert "/map/vectors" not in {c.topic for c in summary.channels.values()}


def test_the_inspect_sheet_draws_the_vectors_over_the_raster(vector_build, tmp_path):
    import cv2

    rid = ShardDataset(vector_build, transform=None, columns=["record_id"])[3]["record_id"]
    out = tmp_path / "sheet.png"
    result = CliRunner().invoke(
        cli, ["inspect", str(vector_build), "--record", rid, "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    panel = cv2.imread(str(out))[:256, 910:1166]
    lane_bgr = np.array([255, 140, 64])  # the lane centreline colour (0.25, 0.55, 1.0)
    assert (np.abs(panel.astype(int) - lane_bgr).max(axis=2) <= 2).sum() > 50


def test_the_town_source_builds_vectors_from_its_own_map(small_record_config, tmp_path):
    from dataclasses import replace

    from nova_data.features.map_vectors import MapVectorConfig
    from nova_data.map_elements import MAP_VECTOR_CLASSES
    from nova_data.reading.check import validate_dataset

    record = replace(small_record_config, map_vectors=MapVectorConfig(enabled=True))
    out = tmp_path / "town"
    cfg = BuildConfig(out=out, source_options={"scenes": 1, "duration_s": 2.0}, record=record)
    assert not build_shards(cfg).failed
    assert validate_dataset(out) == []
    ds = ShardDataset(out, transform=None)
    classes = set()
    for i in range(len(ds)):
        r = ds[i]
        assert r["map_available"] and r["map_vec_valid"].any()
        classes |= {MAP_VECTOR_CLASSES[c] for c in r["map_vec_class"][r["map_vec_valid"]]}
    assert {"lane_centerline", "road_boundary"} <= classes
