"""JSON Schemas of the Foxglove well-known message types nova-data writes (jsonschema
encoding, so Foxglove shows them natively). Written from Foxglove's published field
lists: bytes fields are base64 strings; times are {sec, nsec}."""

from __future__ import annotations

import json

__all__ = ["OPTIONAL_SCHEMAS", "SCHEMAS", "schema_bytes"]

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_BYTES = {"type": "string", "contentEncoding": "base64"}
_NUMS = {"type": "array", "items": {"type": "number"}}


def _obj(title: str, **props) -> dict:
    return {"title": title, "type": "object", "properties": props}


SCHEMAS = {
    "foxglove.FrameTransform": _obj(
        "foxglove.FrameTransform",
        timestamp=_TIME,
        parent_frame_id={"type": "string"},
        child_frame_id={"type": "string"},
        translation=_VEC3,
        rotation=_QUAT,
    ),
    "foxglove.CompressedImage": _obj(
        "foxglove.CompressedImage",
        timestamp=_TIME,
        frame_id={"type": "string"},
        data=_BYTES,
        format={"type": "string"},
    ),
    "foxglove.CameraCalibration": _obj(
        "foxglove.CameraCalibration",
        timestamp=_TIME,
        frame_id={"type": "string"},
        width={"type": "integer"},
        height={"type": "integer"},
        distortion_model={"type": "string"},
        D=_NUMS,
        K=_NUMS,
        R=_NUMS,
        P=_NUMS,
    ),
    "foxglove.RawImage": _obj(
        "foxglove.RawImage",
        timestamp=_TIME,
        frame_id={"type": "string"},
        width={"type": "integer"},
        height={"type": "integer"},
        encoding={"type": "string"},
        step={"type": "integer"},
        data=_BYTES,
    ),
    "foxglove.Grid": _obj(
        "foxglove.Grid",
        timestamp=_TIME,
        frame_id={"type": "string"},
        pose=_POSE,
        column_count={"type": "integer"},
        cell_size={
            "type": "object",
            "properties": {"x": {"type": "number"}, "y": {"type": "number"}},
        },
        row_stride={"type": "integer"},
        cell_stride={"type": "integer"},
        fields={
            "type": "array",
            "items": _obj(
                "foxglove.PackedElementField",
                name={"type": "string"},
                offset={"type": "integer"},
                type={"type": "integer"},
            ),
        },
        data=_BYTES,
    ),
    "foxglove.PosesInFrame": _obj(
        "foxglove.PosesInFrame",
        timestamp=_TIME,
        frame_id={"type": "string"},
        poses={"type": "array", "items": _POSE},
    ),
    "foxglove.Log": _obj(
        "foxglove.Log",
        timestamp=_TIME,
        level={"type": "integer"},
        message={"type": "string"},
        name={"type": "string"},
        file={"type": "string"},
        line={"type": "integer"},
    ),
    "nova_data.Actions": _obj(
        "nova_data.Actions",
        steer_rad={"type": "number"},
        steer_can_rad={"type": ["number", "null"]},
        speed_mps={"type": "number"},
        speed_norm={"type": "number"},
    ),
}


_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_LINE = _obj(
    "foxglove.LinePrimitive",
    type={"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
    pose=_POSE,
    thickness={"type": "number"},
    scale_invariant={"type": "boolean"},
    points={"type": "array", "items": _VEC3},
    color=_COLOR,
    colors={"type": "array", "items": _COLOR},
    indices={"type": "array", "items": {"type": "integer"}},
)
_SPHERE = _obj("foxglove.SpherePrimitive", pose=_POSE, size=_VEC3, color=_COLOR)
_ENTITY = _obj(
    "foxglove.SceneEntity",
    timestamp=_TIME,
    frame_id={"type": "string"},
    id={"type": "string"},
    lifetime=_TIME,
    frame_locked={"type": "boolean"},
    metadata={
        "type": "array",
        "items": _obj("foxglove.KeyValuePair", key={"type": "string"}, value={"type": "string"}),
    },
    arrows={"type": "array"},
    cubes={"type": "array"},
    spheres={"type": "array", "items": _SPHERE},
    cylinders={"type": "array"},
    lines={"type": "array", "items": _LINE},
    triangles={"type": "array"},
    texts={"type": "array"},
    models={"type": "array"},
)
# Registered only by a file that uses them (a mirror of shards with vector-map columns),
# so the files of builds without them keep their bytes.
OPTIONAL_SCHEMAS = {
    "foxglove.SceneUpdate": _obj(
        "foxglove.SceneUpdate",
        deletions={"type": "array"},
        entities={"type": "array", "items": _ENTITY},
    ),
}


def schema_bytes(name: str) -> bytes:
    schema = SCHEMAS[name] if name in SCHEMAS else OPTIONAL_SCHEMAS[name]
    return json.dumps(schema, sort_keys=True).encode()
