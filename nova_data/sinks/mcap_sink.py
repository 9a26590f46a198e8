"""MCAP mirror of a shard: Foxglove well-known messages per frame plus the full record.

Topics (JSON, schemas in :mod:`foxglove_schemas`): ``/tf`` (world -> ego, ego -> camera),
``/camera/image`` (CompressedImage, JPEG), ``/camera/calibration``, ``/depth`` (RawImage
16UC1, metres x 256), ``/map`` and ``/occupancy`` (Grid in the ego frame, one uint8 per
cell with bit k = layer k), ``/future`` (PosesInFrame), ``/goal`` and ``/rationale``
(Log), ``/actions``, and for shards with vector-map columns ``/map/vectors``
(SceneUpdate, :mod:`nova_data.sinks.mcap_vectors`). ``/nova/record`` carries each record
losslessly as a one-row Arrow IPC stream (message encoding ``nova-data.arrow-ipc``),
which is what the reader uses.
The LiDAR points themselves are not in records, so no PointCloud topic is written.
"""

from __future__ import annotations

import base64
import io
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, BinaryIO

import cv2
import numpy as np
import pyarrow as pa
from mcap.reader import make_reader

from nova_data.contract import Contract, arrow_schema, records_to_table, table_to_records
from nova_data.errors import ShardError
from nova_data.sinks.base import PackSettings, PartFiles, ShardInfo, describe_local
from nova_data.sinks.foxglove_mcap import FoxgloveMcapWriter
from nova_data.sinks.foxglove_schemas import SCHEMAS
from nova_data.sinks.mcap_vectors import VECTOR_TOPIC, has_vectors, vector_scene
from nova_data.storage.store import Store

__all__ = ["RECORD_TOPIC", "McapSink", "read_mcap_tables", "write_mcap_shard"]

RECORD_TOPIC = "/nova/record"
RECORD_ENCODING = "nova-data.arrow-ipc"
_TOPICS = {
    "/tf": "foxglove.FrameTransform",
    "/camera/image": "foxglove.CompressedImage",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/depth": "foxglove.RawImage",
    "/map": "foxglove.Grid",
    "/occupancy": "foxglove.Grid",
    "/future": "foxglove.PosesInFrame",
    "/goal": "foxglove.Log",
    "/rationale": "foxglove.Log",
    "/actions": "nova_data.Actions",
}


def _time(us: int) -> dict[str, int]:
    return {"sec": int(us // 1_000_000), "nsec": int(us % 1_000_000) * 1000}


def _quat(wxyz) -> dict[str, float]:
    w, x, y, z = (float(v) for v in wxyz)
    return {"x": x, "y": y, "z": z, "w": w}


def _grid(bits: np.ndarray, res: float, stamp: dict) -> dict[str, Any]:
    """Heading-up tile (L, N, N) -> Foxglove Grid in the ego frame (column = +x, row = +y)."""
    packed = np.zeros(bits.shape[1:], np.uint8)
    for k in range(bits.shape[0]):
        packed |= bits[k].astype(np.uint8) << k
    cells = np.ascontiguousarray(packed[::-1, ::-1].T)
    n = cells.shape[0]
    half = res * n / 2
    return {
        "timestamp": stamp,
        "frame_id": "ego",
        "pose": {
            "position": {"x": -half, "y": -half, "z": 0.0},
            "orientation": _quat((1, 0, 0, 0)),
        },
        "column_count": n,
        "cell_size": {"x": res, "y": res},
        "row_stride": n,
        "cell_stride": 1,
        "fields": [{"name": "layers", "offset": 0, "type": 1}],
        "data": base64.b64encode(cells.tobytes()).decode(),
    }


def _frame_messages(rec: Mapping[str, Any]) -> list[tuple[str, dict]]:
    """A record's messages as (topic, Foxglove JSON message), in the order written."""
    stamp = _time(rec["timestamp_us"])
    res = float(rec["map_resolution_m"])
    return [
        *_transforms(rec, stamp),
        *_camera(rec, stamp),
        ("/depth", _depth(rec, stamp)),
        ("/map", _grid(np.asarray(rec["map_bits"]), res, stamp)),
        ("/occupancy", _grid(np.asarray(rec["occupancy_bits"]), res, stamp)),
        ("/future", _future(rec, stamp)),
        ("/goal", _log(stamp, "goal", rec["goal_prompt"])),
        ("/rationale", _log(stamp, "rationale", rec["rationale"])),
        (
            "/actions",
            {
                "steer_rad": float(rec["steer_rad"]),
                "speed_mps": float(rec["speed_mps"]),
                "speed_norm": float(rec["speed_norm"]),
                "steer_can_rad": None
                if rec["steer_can_rad"] is None
                else float(rec["steer_can_rad"]),
            },
        ),
    ]


def _transforms(rec: Mapping[str, Any], stamp: dict) -> list[tuple[str, dict]]:
    """/tf: world -> ego (the ego pose) and camera -> ego (camera_from_ego)."""
    x, y, z, *q = (float(v) for v in rec["ego_pose"])
    cam = [float(v) for v in rec["camera_from_ego"]]
    return [
        (
            "/tf",
            {
                "timestamp": stamp,
                "parent_frame_id": "world",
                "child_frame_id": "ego",
                "translation": {"x": x, "y": y, "z": z},
                "rotation": _quat(q),
            },
        ),
        (
            "/tf",
            {
                "timestamp": stamp,
                "parent_frame_id": "camera",
                "child_frame_id": "ego",
                "translation": dict(zip("xyz", cam[:3])),
                "rotation": _quat(cam[3:]),
            },
        ),
    ]


def _camera(rec: Mapping[str, Any], stamp: dict) -> list[tuple[str, dict]]:
    """/camera/image (the JPEG as is) and /camera/calibration (pinhole, no distortion)."""
    K = [float(v) for v in rec["camera_intrinsics"]]
    img = cv2.imdecode(np.frombuffer(rec["camera_jpeg"], np.uint8), cv2.IMREAD_COLOR)
    return [
        (
            "/camera/image",
            {
                "timestamp": stamp,
                "frame_id": "camera",
                "format": "jpeg",
                "data": base64.b64encode(rec["camera_jpeg"]).decode(),
            },
        ),
        (
            "/camera/calibration",
            {
                "timestamp": stamp,
                "frame_id": "camera",
                "width": img.shape[1],
                "height": img.shape[0],
                "distortion_model": "plumb_bob",
                "D": [0.0] * 5,
                "K": K,
                "R": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                "P": [K[0], K[1], K[2], 0.0, K[3], K[4], K[5], 0.0, K[6], K[7], K[8], 0.0],
            },
        ),
    ]


def _depth(rec: Mapping[str, Any], stamp: dict) -> dict:
    """The depth PNG as a raw 16UC1 image (1/256 m per unit, 0 = no depth)."""
    depth = cv2.imdecode(np.frombuffer(rec["depth_u16"], np.uint8), cv2.IMREAD_UNCHANGED)
    h, w = depth.shape
    return {
        "timestamp": stamp,
        "frame_id": "camera",
        "width": w,
        "height": h,
        "encoding": "16UC1",
        "step": 2 * w,
        "data": base64.b64encode(depth.astype("<u2").tobytes()).decode(),
    }


def _future(rec: Mapping[str, Any], stamp: dict) -> dict:
    """The valid future poses (ego frame) as a PosesInFrame."""
    return {
        "timestamp": stamp,
        "frame_id": "ego",
        "poses": [
            {
                "position": {"x": float(px), "y": float(py), "z": 0.0},
                "orientation": _quat((np.cos(yaw / 2), 0, 0, np.sin(yaw / 2))),
            }
            for (px, py, yaw), ok in zip(rec["future_xyyaw"], rec["future_valid"])
            if ok
        ],
    }


def _log(stamp: dict, name: str, text: str) -> dict:
    """A Foxglove Log message (level 2, info) carrying ``text``."""
    return {"timestamp": stamp, "level": 2, "message": text, "name": name, "file": "", "line": 0}


def write_mcap_shard(
    records: Iterable[Mapping[str, Any]],
    rel: str,
    store: Store,
    contract: Contract,
    dims: Mapping[str, int],
    metadata: Mapping[str, str],
) -> ShardInfo:
    """Write the MCAP mirror of ``records`` (streamed once) to ``rel`` (published whole)."""
    schema = arrow_schema(contract, dims, metadata)
    rows = 0
    with store.writing(rel) as tmp:
        with open(tmp, "wb") as fh:
            out = FoxgloveMcapWriter(fh, "nova-data")
            # Every schema, then every channel, before the first message: a reader sees
            # the same header whatever the records hold.
            for name in SCHEMAS:
                out.schema(name)
            for topic, name in _TOPICS.items():
                out.channel(topic, name)
            vectors = has_vectors(dims)
            if vectors:  # only then: mirrors of shards without vectors keep their bytes
                out.channel(VECTOR_TOPIC, "foxglove.SceneUpdate")
            record_channel = out.writer.register_channel(
                RECORD_TOPIC, RECORD_ENCODING, 0, {"contract_version": str(contract.version)}
            )
            for seq, rec in enumerate(records):
                t_ns = int(rec["timestamp_us"]) * 1000
                for topic, msg in _frame_messages(rec):
                    out.add_json(topic, _TOPICS[topic], t_ns, msg, seq, sort_keys=True)
                if vectors:
                    scene = vector_scene(rec, _time(rec["timestamp_us"]))
                    out.add_json(VECTOR_TOPIC, "foxglove.SceneUpdate", t_ns, scene, seq)
                sink = io.BytesIO()
                with pa.ipc.new_stream(sink, schema) as ipc:
                    ipc.write_table(records_to_table([rec], contract, dims, metadata))
                out.writer.add_message(record_channel, t_ns, sink.getvalue(), t_ns, seq)
                rows += 1
            out.finish()
        return describe_local(tmp, rel, rows, 0)


def read_mcap_tables(source: Path | BinaryIO, *, name: str | None = None) -> pa.Table:
    """The records of an MCAP shard (a path or a seekable binary file) as one Arrow table."""
    if isinstance(source, str | Path):
        with open(source, "rb") as fh:
            return read_mcap_tables(fh, name=str(source))
    name = name or getattr(source, "name", "MCAP shard")
    tables = []
    for _, channel, message in make_reader(source).iter_messages(topics=[RECORD_TOPIC]):
        if channel.message_encoding != RECORD_ENCODING:
            raise ShardError(f"{name}: {RECORD_TOPIC} has encoding {channel.message_encoding!r}")
        tables.append(pa.ipc.open_stream(message.data).read_all())
    if not tables:
        raise ShardError(f"{name}: no {RECORD_TOPIC} messages")
    return pa.concat_tables(tables)


class McapSink:
    """The MCAP mirror (:class:`nova_data.sinks.base.Sink`): the parts' records decoded
    and written as Foxglove messages plus the full record per frame."""

    name, suffix = "mcap", ".mcap"

    def write(self, parts: PartFiles, rel: str, settings: PackSettings) -> ShardInfo:
        contract, dims = settings.contract, settings.dims
        records = (
            rec for table in parts.tables() for rec in table_to_records(table, contract, dims)
        )
        return write_mcap_shard(records, rel, parts.store, contract, dims, settings.metadata)
