"""The record contract: loading, Arrow schema, codec round trip and the validator."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pytest

from nova_data.contract import (
    METADATA_VERSION_KEY,
    arrow_schema,
    check_record,
    contract_from_json,
    load_contract,
    records_to_table,
    table_to_records,
    validate_record,
    validate_table,
)
from nova_data.errors import SchemaError
from tests.factories import make_record

# The fields ../shared/DESIGN.md asks every record to have (its suggested column names).
DESIGN_COLUMNS = [
    "record_id",
    "dataset",
    "split",
    "log_id",
    "scene_id",
    "frame_index",
    "timestamp_us",
    "ego_pose",
    "camera_jpeg",
    "camera_intrinsics",
    "depth_u16",
    "depth_valid",
    "depth_tokens",
    "depth_coverage",
    "map_bits",
    "map_resolution_m",
    "goal_east_m",
    "goal_north_m",
    "goal_yaw_deg",
    "goal_prompt",
    "goal_token_ids",
    "steer_rad",
    "steer_can_rad",
    "speed_mps",
    "speed_norm",
    "future_xyyaw",
    "agents",
    "occupancy_bits",
    "episode_goal_pose",
    "route_length_m",
    "prev_record_id",
    "rationale",
    "rationale_token_ids",
]

SMALL = {
    "depth_height": 36,
    "depth_width": 64,
    "map_size": 32,
    "image_height": 16,
    "image_width": 24,
}


def test_contract_has_every_design_column(contract):
    assert contract.version == 4
    missing = [c for c in DESIGN_COLUMNS if c not in contract.names]
    assert missing == []
    for spec in contract.fields:
        assert spec.description, spec.name


def test_older_contracts_still_load_and_each_version_only_adds_fields(contract):
    """Shards written before v4 name contract v1, v2 or v3 in their manifest: all must
    still load; v2 adds the past speeds (and their dimension) to v1, v3 the goal modes'
    columns and the ego box to v2, v4 the availability flags and the end-to-end planning
    labels (and the waymo_e2e dataset) to v3, nothing removed or renamed."""
    v1, v2, v3 = load_contract(1), load_contract(2), load_contract(3)
    assert (v1.version, v2.version, v3.version) == (1, 2, 3)
    assert [n for n in v2.names if n not in v1.names] == ["past_speed_mps"]
    assert [n for n in v1.names if n not in v2.names] == []
    assert v2.dims == {**v1.dims, "past_steps": 10}
    assert [n for n in v3.names if n not in v2.names] == [
        "ego_dimensions_m",
        "goal_command",
        "goal_intent",
        "goal_route_turn",
        "goal_route_distance_m",
    ]
    assert [n for n in v2.names if n not in v3.names] == []
    assert v3.dims == v2.dims
    for name in v2.names:  # the older fields are specified alike
        assert v3.field(name) == v2.field(name), name
    assert [n for n in contract.names if n not in v3.names] == [
        "depth_available",
        "agents_available",
        "light_ahead",
        "source_frame_name",
        "source_future_xy",
        "rated_xy",
        "rated_scores",
        "rated_points",
        "rated_entries",
        "source_speed_mps",
        "scenario_cluster",
    ]
    assert [n for n in v3.names if n not in contract.names] == []
    assert contract.dims == v3.dims
    changed = [n for n in v3.names if contract.field(n) != v3.field(n)]
    assert changed == ["dataset", "goal_intent"]  # a new dataset; the intent's source said
    # waymo_e2e came with v4; av2 and py123d joined v4 and v5 in place, values without a
    # column (docs/conventions.md), so their records and the others' share one version.
    assert contract.field("dataset").allowed == (
        *v3.field("dataset").allowed,
        "waymo_e2e",
        "av2",
        "py123d",
    )
    assert load_contract(5).field("dataset") == contract.field("dataset")
    intent3, intent4 = v3.field("goal_intent"), contract.field("goal_intent")
    assert (intent4.dtype, intent4.minimum, intent4.maximum) == (
        intent3.dtype,
        intent3.minimum,
        intent3.maximum,
    )


def test_unknown_version_is_a_clear_error():
    with pytest.raises(SchemaError, match="no record contract v99"):
        load_contract(99)


def test_duplicate_field_is_rejected(contract):
    doc = json.loads(json.dumps(contract.raw))
    doc["fields"].append(dict(doc["fields"][0]))
    with pytest.raises(SchemaError, match="duplicate fields \\['record_id'\\]"):
        contract_from_json(doc)


def test_arrow_schema_types_and_metadata(contract):
    schema = arrow_schema(contract)
    assert schema.metadata[METADATA_VERSION_KEY] == b"4"
    map_field = schema.field("map_bits")
    assert map_field.type == pa.binary(8 * 256 * 256 // 8)
    assert json.loads(map_field.metadata[b"shape"]) == [8, 256, 256]
    tokens = schema.field("depth_tokens")
    assert tokens.type == pa.binary(16 * 16 * 4)
    assert tokens.metadata[b"dtype"] == b"float32"
    assert schema.field("goal_token_ids").type == pa.list_(pa.int32(), 8)
    assert schema.field("steer_can_rad").nullable
    assert not schema.field("steer_rad").nullable


def test_dims_override_changes_sizes(contract):
    schema = arrow_schema(contract, {"map_size": 125})
    # 8 * 125 * 125 bits, rounded up to whole bytes.
    assert schema.field("map_bits").type == pa.binary((8 * 125 * 125 + 7) // 8)
    with pytest.raises(SchemaError, match="unknown contract dimension 'map_px'"):
        arrow_schema(contract, {"map_px": 3})


def test_valid_record_passes(contract):
    assert validate_record(make_record(contract, dims=SMALL), contract, SMALL) == []


def test_round_trip_through_arrow(contract):
    records = [make_record(contract, seed=i, dims=SMALL) for i in range(3)]
    table = records_to_table(records, contract, SMALL)
    assert validate_table(table, contract) == []
    back = table_to_records(table, contract, SMALL)
    for original, decoded in zip(records, back):
        for name, value in original.items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(decoded[name], value, err_msg=name)
                assert decoded[name].dtype == value.dtype, name
            elif isinstance(value, np.floating):
                assert decoded[name] == pytest.approx(float(value)), name
            else:
                assert decoded[name] == value, name


def test_validator_reports_every_violation_by_field(contract):
    record = make_record(contract, dims=SMALL)
    record["speed_mps"] = np.float32(np.nan)
    record["speed_norm"] = np.float32(1.5)
    record["map_bits"] = record["map_bits"][:, :, :-1]
    record["depth_tokens"] = record["depth_tokens"].astype(np.float64)
    record["dataset"] = "kitti"
    record["steer_rad"] = None
    record["camera_jpeg"] = b"not a jpeg"
    del record["goal_prompt"]
    record["goal_promt"] = "typo"
    problems = validate_record(record, contract, SMALL)
    text = "\n".join(problems)
    assert "speed_mps: contains NaN" in text
    assert "speed_norm: value 1.5 above maximum 1.0" in text
    assert "map_bits: expected shape (8, 32, 32), got (8, 32, 31)" in text
    assert "depth_tokens: expected dtype float32, got float64" in text
    assert "dataset: 'kitti' not one of" in text
    assert "steer_rad: null in a non-nullable field" in text
    assert "camera_jpeg: not a JPEG file" in text
    assert "goal_prompt: missing" in text
    assert "goal_promt: not a field of contract v4" in text
    assert len(problems) == 9
    with pytest.raises(SchemaError) as info:
        check_record(record, contract, SMALL)
    assert len(info.value.violations) == 9
    assert "synthetic/log-0/ep-0/000000" in str(info.value)


def test_encoded_image_size_is_checked(contract):
    record = make_record(contract, dims=SMALL)
    bigger = dict(SMALL, image_height=32)
    problems = validate_record(record, contract, bigger)
    assert any(p.startswith("camera_jpeg: encoded image has shape (16, 24, 3)") for p in problems)
    assert any(p.startswith("depth_valid") for p in problems) is False


def test_table_validation_names_rows_and_columns(contract):
    records = [make_record(contract, seed=i, dims=SMALL) for i in range(2)]
    records[1]["goal_yaw_deg"] = np.float32(270.0)
    table = records_to_table(records, contract, SMALL)
    problems = validate_table(table, contract)
    assert problems == [
        "row 1 (synthetic/log-1/ep-0/000001) goal_yaw_deg: value 270.0 above maximum 180.0"
    ]
    dropped = table.drop_columns(["rationale"])
    assert validate_table(dropped, contract) == ["rationale: column missing"]
    retyped = table.set_column(
        table.schema.get_field_index("frame_index"),
        "frame_index",
        table.column("frame_index").cast(pa.int64()),
    )
    assert validate_table(retyped, contract) == ["frame_index: column type int64, expected int32"]
