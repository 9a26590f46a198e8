"""WOD-E2E's ``E2EDFrame`` on the wire: field numbers and a decoder (no generated code).

Field numbers from waymo_open_dataset's end_to_end_driving_data.proto and dataset.proto
(shared/reference/wod-e2e-format.md, section 3):

* E2EDFrame: frame 1 (Frame), future_states 5, past_states 6 (EgoTrajectoryStates),
  intent 7 (EgoIntent.Intent enum), preference_trajectories 8 (repeated).
* EgoTrajectoryStates: pos_x 1, pos_y 2, pos_z 3, vel_x 4, vel_y 5, accel_x 6, accel_y 7
  (packed float32), preference_score 8 (float, fixed32; -1 is a placeholder).
* Frame: context 1 (name 1, camera_calibrations 2), timestamp_micros 2, images 4.
* CameraCalibration: name 1, intrinsic 2 (doubles f_u, f_v, c_u, c_v, k1, k2, p1, p2, k3),
  extrinsic 3 (Transform: 16 doubles row-major, camera -> vehicle), width 4, height 5.
* CameraImage: name 1, image 2 (JPEG).

proto2 ``repeated double`` fields are written one fixed64 value per field by protoc and
packed by other writers: both are accepted. Unknown fields are skipped, as protobuf does.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nova_data.errors import SourceError
from nova_data.formats.protobuf_wire import decode_fields, packed_doubles, read_varint

__all__ = [
    "CAMERA_NAMES",
    "INTENT_NAMES",
    "Calibration",
    "E2EFrame",
    "Trajectory",
    "camera_jpeg",
    "decode_frame",
    "frame_name_prefix",
    "split_frame_name",
]

CAMERA_NAMES = {
    1: "FRONT",
    2: "FRONT_LEFT",
    3: "FRONT_RIGHT",
    4: "SIDE_LEFT",
    5: "SIDE_RIGHT",
    6: "REAR_LEFT",
    7: "REAR",
    8: "REAR_RIGHT",
}
INTENT_NAMES = ("UNKNOWN", "GO_STRAIGHT", "GO_LEFT", "GO_RIGHT")

# E2EDFrame
FRAME, FUTURE, PAST, INTENT, PREFERENCE = 1, 5, 6, 7, 8
# Frame / Context
CONTEXT, TIMESTAMP, IMAGES = 1, 2, 4
NAME, CALIBRATIONS = 1, 2
# EgoTrajectoryStates
POS_X, POS_Y, POS_Z, VEL_X, VEL_Y, ACC_X, ACC_Y, SCORE = 1, 2, 3, 4, 5, 6, 7, 8
# CameraCalibration / CameraImage
CAL_NAME, CAL_INTRINSIC, CAL_EXTRINSIC, CAL_WIDTH, CAL_HEIGHT = 1, 2, 3, 4, 5
IMG_NAME, IMG_JPEG = 1, 2

_NAME_RE = re.compile(r"^(?P<seq>[0-9A-Za-z_]+)-(?P<index>\d+)$")


@dataclass(frozen=True)
class Trajectory:
    """One EgoTrajectoryStates, ego frame at the frame's time (x forward, y left, m).

    ``x``, ``y`` (N,) float64 m; ``z`` (N,) or empty; ``vx``, ``vy`` (N,) m/s or empty;
    ``score``: the preference score, None when the message has none.
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    z: NDArray[np.float64]
    vx: NDArray[np.float64]
    vy: NDArray[np.float64]
    score: float | None

    @property
    def xy(self) -> NDArray[np.float64]:
        """(N, 2) float64 positions, m."""
        return np.stack([self.x, self.y], axis=1) if len(self.x) else np.zeros((0, 2))


@dataclass(frozen=True)
class Calibration:
    """One camera's calibration: Waymo ``intrinsic`` (9 or 10 values: f_u, f_v, c_u, c_v,
    k1, k2, p1, p2, k3), ``extrinsic`` (4, 4) vehicle_from_camera (Waymo camera axes),
    ``width`` / ``height`` px."""

    name: int
    intrinsic: tuple[float, ...]
    extrinsic: NDArray[np.float64]
    width: int
    height: int


@dataclass(frozen=True)
class E2EFrame:
    """What a record holds besides the pixels: ``name`` (``<sequence>-<index>``),
    ``timestamp_us`` as stored (often 0), ``intent`` (EgoIntent value), ``past`` and
    ``future`` (None when absent), ``preferences`` (every entry, placeholders included),
    ``calibrations`` by camera name, and ``image_names`` in the order of the images."""

    name: str
    sequence: str
    index: int
    timestamp_us: int
    intent: int
    past: Trajectory | None
    future: Trajectory | None
    preferences: tuple[Trajectory, ...]
    calibrations: dict[int, Calibration]
    image_names: tuple[int, ...]


def split_frame_name(name: str, where: str) -> tuple[str, int]:
    """``<sequence id>-<frame index>`` -> (sequence id, index); SourceError otherwise."""
    m = _NAME_RE.match(name)
    if m is None:
        raise SourceError(f"{where}: frame name {name!r} is not '<sequence id>-<frame index>'")
    index = int(m["index"])
    if index >= 2**31:  # the index keeps int32 frame numbers; a 10 Hz sequence has < 1,000
        raise SourceError(f"{where}: frame name {name[:60]!r}: frame index {index} is too large")
    return m["seq"], index


def _floats(values: list, where: str) -> NDArray[np.float64]:
    """A ``repeated float`` field: packed runs (memoryview) and / or single fixed32 values."""
    parts = []
    for v in values:
        raw = bytes(v)
        if len(raw) % 4:
            raise SourceError(f"{where}: packed floats of {len(raw)} bytes (not a multiple of 4)")
        parts.append(np.frombuffer(raw, "<f4"))
    out = np.concatenate(parts).astype(np.float64) if parts else np.zeros(0)
    if not np.all(np.isfinite(out)):
        raise SourceError(f"{where}: NaN or infinite values")
    return out


def _group(data, where: str) -> dict[int, list]:
    out: dict[int, list] = {}
    for number, _, value in decode_fields(data, where):
        out.setdefault(number, []).append(value)
    return out


def _trajectory(data, where: str) -> Trajectory:
    f = _group(data, where)
    x = _floats(f.get(POS_X, []), f"{where} pos_x")
    y = _floats(f.get(POS_Y, []), f"{where} pos_y")
    if len(x) != len(y):
        raise SourceError(f"{where}: {len(x)} pos_x but {len(y)} pos_y values")
    z = _floats(f.get(POS_Z, []), f"{where} pos_z")
    vx = _floats(f.get(VEL_X, []), f"{where} vel_x")
    vy = _floats(f.get(VEL_Y, []), f"{where} vel_y")
    score = None
    if SCORE in f:
        raw = f[SCORE][-1]
        if not isinstance(raw, bytes) or len(raw) != 4:
            raise SourceError(f"{where}: preference_score is not a float")
        score = float(struct.unpack("<f", raw)[0])
        if not np.isfinite(score):
            raise SourceError(f"{where}: preference_score is not finite")
    return Trajectory(x, y, z, vx, vy, score)


def _calibration(data, where: str) -> Calibration:
    f = _group(data, where)
    if CAL_NAME not in f:
        raise SourceError(f"{where}: camera calibration without a name")
    name = int(f[CAL_NAME][-1])
    intrinsic = tuple(d for v in f.get(CAL_INTRINSIC, []) for d in packed_doubles(v))
    if len(intrinsic) < 4:
        raise SourceError(f"{where}: camera {name} intrinsic has {len(intrinsic)} values")
    if CAL_EXTRINSIC not in f:
        raise SourceError(f"{where}: camera {name} has no extrinsic")
    m = [d for v in _group(f[CAL_EXTRINSIC][-1], where).get(1, []) for d in packed_doubles(v)]
    if len(m) != 16:
        raise SourceError(f"{where}: camera {name} extrinsic has {len(m)} values, not 16")
    width, height = int(f.get(CAL_WIDTH, [0])[-1]), int(f.get(CAL_HEIGHT, [0])[-1])
    if width <= 0 or height <= 0:
        raise SourceError(f"{where}: camera {name} size {width}x{height}")
    return Calibration(name, intrinsic, np.array(m, np.float64).reshape(4, 4), width, height)


def frame_name_prefix(data: bytes | memoryview) -> str | None:
    """The frame name from the first bytes of a serialized E2EDFrame, or None when they do
    not reach it (a writer that put other fields first, or a cut-off prefix).

    protoc writes fields in number order, so frame (1) -> context (1) -> name (1) open
    the record: an index pass reads a few hundred bytes per record, not its images.
    """
    view, pos = memoryview(data), 0
    try:
        for depth in range(3):
            key, pos = read_varint(view, pos, "prefix")
            if key != (1 << 3 | 2):  # field 1, length-delimited
                return None
            length, pos = read_varint(view, pos, "prefix")
            if depth == 2:  # the name itself
                if pos + length > len(view):
                    return None
                return bytes(view[pos : pos + length]).decode()
            # descend: the submessage's own fields start here
    except (SourceError, UnicodeDecodeError):  # the prefix ends inside the name
        return None
    return None


def decode_frame(data: bytes | memoryview, where: str) -> E2EFrame:
    """The E2EDFrame in ``data`` without its pixels; ``where`` names the file and offset."""
    top = _group(data, where)
    if FRAME not in top:
        raise SourceError(f"{where}: E2EDFrame without a frame")
    frame = _group(top[FRAME][-1], f"{where} frame")
    context = _group(frame[CONTEXT][-1], f"{where} context") if CONTEXT in frame else {}
    if NAME not in context:
        raise SourceError(f"{where}: frame without context.name")
    name = bytes(context[NAME][-1]).decode("utf-8", "replace")
    sequence, index = split_frame_name(name, where)
    at = f"{where} ({name})"
    calibrations: dict[int, Calibration] = {}
    for raw in context.get(CALIBRATIONS, []):
        cal = _calibration(raw, f"{at} camera_calibrations")
        if cal.name in calibrations:
            raise SourceError(f"{at}: two calibrations of camera {cal.name}")
        calibrations[cal.name] = cal
    image_names = []
    for raw in frame.get(IMAGES, []):
        names = [v for n, _, v in decode_fields(raw, f"{at} images") if n == IMG_NAME]
        image_names.append(int(names[-1]) if names else 0)
    ts = int(frame.get(TIMESTAMP, [0])[-1])
    intent = int(top.get(INTENT, [0])[-1])
    if intent not in range(len(INTENT_NAMES)):
        raise SourceError(f"{at}: intent {intent} is not an EgoIntent value (0-3)")
    past = _trajectory(top[PAST][-1], f"{at} past_states") if PAST in top else None
    future = _trajectory(top[FUTURE][-1], f"{at} future_states") if FUTURE in top else None
    prefs = tuple(
        _trajectory(raw, f"{at} preference_trajectories[{k}]")
        for k, raw in enumerate(top.get(PREFERENCE, []))
    )
    return E2EFrame(
        name, sequence, index, ts, intent, past, future, prefs, calibrations, tuple(image_names)
    )


def camera_jpeg(data: bytes | memoryview, camera: int, where: str) -> bytes:
    """The JPEG of camera ``camera`` (CameraName) in a serialized E2EDFrame."""
    top = _group(data, where)
    if FRAME not in top:
        raise SourceError(f"{where}: E2EDFrame without a frame")
    for number, _, raw in decode_fields(top[FRAME][-1], f"{where} frame"):
        if number != IMAGES:
            continue
        fields = _group(raw, f"{where} images")
        if fields.get(IMG_NAME, [0])[-1] == camera and IMG_JPEG in fields:
            return bytes(fields[IMG_JPEG][-1])
    raise SourceError(f"{where}: no {CAMERA_NAMES.get(camera, camera)} image")
