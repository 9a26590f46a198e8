"""A log's tables (Feather v2): the ego poses, the sensors' calibration and intrinsics,
and the annotated cuboids. Quaternions are scalar first (qw, qx, qy, qz); ``a_SE3_b`` maps
points of frame b into frame a, so the poses are ``city_from_ego`` and the calibration
``ego_from_sensor`` (:class:`~nova_data.geometry.se3.SE3`'s naming).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
from numpy.typing import NDArray

from nova_data.errors import SourceError
from nova_data.geometry.quaternion import rotation_from_quaternion
from nova_data.geometry.se3 import SE3

__all__ = [
    "CameraIntrinsics",
    "Cuboids",
    "PoseTrack",
    "read_annotations",
    "read_calibration",
    "read_intrinsics",
    "read_poses",
    "read_table",
]

_POSE = ("qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")


def read_table(path: Path, columns: dict[str, str]) -> dict[str, np.ndarray]:
    """The named columns of a Feather file as arrays, each checked to be of its Arrow type
    (``columns``: name -> type name, e.g. "int64", "double", "string") and, if numeric,
    finite. SourceError names the file and the column."""
    try:
        table = feather.read_table(path, memory_map=True)
    except (OSError, pa.ArrowInvalid) as exc:
        raise SourceError(f"{path}: not a readable Feather file ({exc})") from exc
    out = {}
    for name, kind in columns.items():
        if name not in table.column_names:
            raise SourceError(f"{path}: no column {name!r} (has {table.column_names})")
        col = table.column(name)
        if str(col.type) != kind:
            raise SourceError(f"{path}: column {name!r} is {col.type}, not {kind}")
        if kind == "string":
            values = col.to_pylist()
            if any(v is None for v in values):
                raise SourceError(f"{path}: column {name!r} has nulls")
            out[name] = np.array(values, dtype=object)
            continue
        if col.null_count:
            raise SourceError(f"{path}: column {name!r} has {col.null_count} nulls")
        values = col.to_numpy()
        if values.dtype.kind == "f" and not np.isfinite(values).all():
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise SourceError(f"{path}: column {name!r} row {bad} is not finite")
        out[name] = values
    return out


def _rotations(t: dict, path: Path, what) -> NDArray[np.float64]:
    return np.stack(
        [
            rotation_from_quaternion(
                [t["qw"][i], t["qx"][i], t["qy"][i], t["qz"][i]], name=f"{path} {what(i)}"
            )
            for i in range(len(t["qw"]))
        ]
    ).reshape(-1, 3, 3)


@dataclass(frozen=True)
class PoseTrack:
    """``city_from_ego`` at each of (N,) sorted int64 ``timestamps_ns``: (N, 3, 3)
    ``rotations`` and (N, 3) ``translations`` (m, the city frame)."""

    path: Path
    timestamps_ns: NDArray[np.int64]
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]

    def at(self, timestamp_ns: int) -> SE3:
        """The pose logged at exactly ``timestamp_ns`` (AV2 logs one at every sensor
        timestamp); SourceError naming the file and the time otherwise."""
        i = int(np.searchsorted(self.timestamps_ns, timestamp_ns))
        if i == len(self.timestamps_ns) or self.timestamps_ns[i] != timestamp_ns:
            raise SourceError(f"{self.path}: no ego pose at {int(timestamp_ns)} ns")
        return SE3(self.rotations[i], self.translations[i])


def read_poses(path: Path) -> PoseTrack:
    """``city_SE3_egovehicle.feather``: the ego's pose track. The dataset writes it in
    time order; timestamps that repeat or go back are refused (SourceError naming the
    file, the row and the time)."""
    t = read_table(path, {"timestamp_ns": "int64", **{k: "double" for k in _POSE}})
    stamps = t["timestamp_ns"]
    step = np.diff(stamps)
    if len(stamps) and np.any(step <= 0):
        k = int(np.flatnonzero(step <= 0)[0])
        what = "two poses at" if step[k] == 0 else "poses out of time order: row"
        where = f"{int(stamps[k])} ns" if step[k] == 0 else f"{k + 1} at {int(stamps[k + 1])} ns"
        raise SourceError(f"{path}: {what} {where}")
    rotations = _rotations(t, path, lambda i: f"pose at {int(stamps[i])} ns")
    translations = np.stack([t["tx_m"], t["ty_m"], t["tz_m"]], axis=1)
    return PoseTrack(path, stamps, rotations, translations)


def read_calibration(path: Path) -> dict[str, SE3]:
    """``calibration/egovehicle_SE3_sensor.feather``: sensor name -> ``ego_from_sensor``
    (cameras in OpenCV axes: x right, y down, z out of the lens)."""
    t = read_table(path, {"sensor_name": "string", **{k: "double" for k in _POSE}})
    names = [str(n) for n in t["sensor_name"]]
    if len(set(names)) != len(names):
        raise SourceError(f"{path}: a sensor is listed twice")
    rotations = _rotations(t, path, lambda i: names[i])
    return {
        n: SE3(rotations[i], [t["tx_m"][i], t["ty_m"][i], t["tz_m"][i]])
        for i, n in enumerate(names)
    }


@dataclass(frozen=True)
class CameraIntrinsics:
    """One camera's (3, 3) float64 pinhole ``matrix`` (px) and image size; the released
    images are undistorted (k1-k3 describe the original lens and are not applied)."""

    matrix: NDArray[np.float64]
    width_px: int
    height_px: int


def read_intrinsics(path: Path) -> dict[str, CameraIntrinsics]:
    """``calibration/intrinsics.feather``: camera name -> its intrinsics."""
    cols = {"sensor_name": "string", "fx_px": "double", "fy_px": "double"}
    cols |= {"cx_px": "double", "cy_px": "double", "height_px": "uint16", "width_px": "uint16"}
    t = read_table(path, cols)
    out = {}
    for i, name in enumerate(str(n) for n in t["sensor_name"]):
        fx, fy = float(t["fx_px"][i]), float(t["fy_px"][i])
        if fx <= 0 or fy <= 0 or not t["width_px"][i] or not t["height_px"][i]:
            raise SourceError(f"{path}: {name}: focal lengths and size must be positive")
        k = np.array([[fx, 0.0, t["cx_px"][i]], [0.0, fy, t["cy_px"][i]], [0.0, 0.0, 1.0]])
        out[name] = CameraIntrinsics(k, int(t["width_px"][i]), int(t["height_px"][i]))
    return out


@dataclass(frozen=True)
class Cuboids:
    """Every annotated cuboid of a log, one row each: ``timestamps_ns`` (N,) (the sweeps'),
    ``track_ids`` and ``categories`` (N,) str, ``sizes`` (N, 3) length, width, height m,
    ``rotations`` (N, 3, 3) and ``centres`` (N, 3) m in the ego frame at that time."""

    timestamps_ns: NDArray[np.int64]
    track_ids: NDArray[np.object_]
    categories: NDArray[np.object_]
    sizes: NDArray[np.float64]
    rotations: NDArray[np.float64]
    centres: NDArray[np.float64]
    path: Path | None = None  # the file read, for errors

    def at(self, timestamp_ns: int) -> NDArray[np.int64]:
        """The rows annotated at ``timestamp_ns``."""
        return np.flatnonzero(self.timestamps_ns == timestamp_ns)


def read_annotations(path: Path) -> Cuboids:
    """``annotations.feather`` (none in the test split: the caller checks it exists)."""
    cols = {"timestamp_ns": "int64", "track_uuid": "string", "category": "string"}
    cols |= {k: "double" for k in ("length_m", "width_m", "height_m", *_POSE)}
    t = read_table(path, cols)
    sizes = np.stack([t["length_m"], t["width_m"], t["height_m"]], axis=1)
    if np.any(sizes <= 0):
        row = int(np.flatnonzero((sizes <= 0).any(axis=1))[0])
        raise SourceError(f"{path}: cuboid row {row} has a size that is not positive")
    stamps = t["timestamp_ns"]
    return Cuboids(
        timestamps_ns=stamps,
        track_ids=t["track_uuid"],
        categories=t["category"],
        sizes=sizes,
        rotations=_rotations(t, path, lambda i: f"cuboid row {i} at {int(stamps[i])} ns"),
        centres=np.stack([t["tx_m"], t["ty_m"], t["tz_m"]], axis=1),
        path=path,
    )
