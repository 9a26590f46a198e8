"""Discovery and reading of Waymo segments: v2 Parquet components or v1 TFRecords.

v2 layout: ``<root>/<split>/<component>/<segment>.parquet``. v1: ``segment-<name>*.tfrecord``
anywhere under the root (the split is the nearest training / validation / testing folder).
A TFRecord whose name contains a v2 segment's name gives that segment its map; a TFRecord
with no v2 components is a full v1 segment, decoded into the same component tables
(:mod:`nova_data.sources.waymo.v1_frames`). Columns are selected by name and cast
defensively (real files mix float32 and float64); unknown columns are ignored.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.errors import SourceError

if TYPE_CHECKING:
    from nova_data.sources.waymo.v1_frames import V1Index

__all__ = [
    "CAMERA_NAMES",
    "REQUIRED",
    "Segment",
    "TopScan",
    "component_columns",
    "discover",
    "read_columns",
]

# Column-name prefixes of the v2 components, and the sensors records use.
CAM, LID = "[CameraImageComponent].", "[LiDARComponent]."
CAL, LCAL = "[CameraCalibrationComponent].", "[LiDARCalibrationComponent]."
BOX = "[LiDARBoxComponent]."
FRONT, TOP = 1, 1  # CameraName.FRONT, LaserName.TOP
# CameraName values of the five cameras (dataset.proto).
CAMERA_NAMES = {1: "FRONT", 2: "FRONT_LEFT", 3: "FRONT_RIGHT", 4: "SIDE_LEFT", 5: "SIDE_RIGHT"}
INTRINSICS = ("f_u", "f_v", "c_u", "c_v", "k1", "k2", "p1", "p2", "k3")
# One TOP return as read: (flat float32 range-image values, shape [H, W, C], flat float32
# per-pixel poses), each None when absent.
TopScan = tuple[np.ndarray | None, list[int] | None, np.ndarray | None]
REQUIRED = ("camera_image", "camera_calibration", "lidar", "lidar_calibration", "vehicle_pose")
OPTIONAL = ("lidar_pose", "lidar_box", "stats")


V1_NAME = re.compile(r"segment-(?P<name>.+?)(_with_camera_labels)?\.tfrecord")
V1_SPLITS = ("training", "validation", "testing")


@dataclass
class Segment:
    """One segment. ``v1``: its sensors come from ``tfrecord`` (no v2 components)."""

    name: str
    split: str
    components: dict[str, Path] = field(default_factory=dict)
    tfrecord: Path | None = None
    v1: bool = False
    _v1_index: V1Index | None = field(default=None, repr=False)

    def file(self, component: str) -> Path | None:
        """The file a component is read from (the TFRecord for a v1 segment), for errors."""
        return self.tfrecord if self.v1 else self.components.get(component)

    def v1_index(self) -> V1Index:
        """The v1 segment's index (read once, on first use)."""
        from nova_data.sources.waymo.v1_frames import read_v1_index

        if self._v1_index is None:
            self._v1_index = read_v1_index(self.tfrecord, self.name)
        return self._v1_index

    def release(self) -> None:
        """Drop the v1 index (memory is per segment, not per dataset)."""
        self._v1_index = None


def discover(root: Path) -> dict[str, Segment]:
    """Segments under ``root`` by context name, with their component files and TFRecord."""
    root = Path(root)
    segments: dict[str, Segment] = {}
    for path in sorted(root.glob("*/*/*.parquet")):
        split, component = path.parent.parent.name, path.parent.name
        seg = segments.setdefault(path.stem, Segment(path.stem, split))
        seg.components[component] = path
    v2 = set(segments)
    for path in sorted(root.rglob("*.tfrecord*")):
        matched = [segments[name] for name in v2 if name in path.name]
        for seg in matched:
            seg.tfrecord = path
        m = V1_NAME.fullmatch(path.name)
        if not matched and m:
            split = next((p for p in reversed(path.parts) if p.split("_")[0] in V1_SPLITS), "")
            segments[m["name"]] = Segment(m["name"], split.split("_")[0], tfrecord=path, v1=True)
    return segments


def component_columns(seg: Segment, component: str) -> list[str] | None:
    """Column names of one component, or None when the segment has no such file."""
    if seg.v1:
        return seg.v1_index().tables[component].schema.names
    path = seg.components.get(component)
    if path is None:
        return None
    try:
        return pq.read_schema(path).names
    except (OSError, pa.ArrowException, ValueError) as exc:
        raise SourceError(f"{path}: unreadable Parquet for segment {seg.name} ({exc})") from exc


def read_columns(
    seg: Segment, component: str, columns: dict[str, pa.DataType | None], *, required: bool = True
) -> dict[str, list] | None:
    """Named columns of one component as Python lists (cast to the given type when set).

    Raises SourceError naming the file and segment for a missing file or column.
    """
    if seg.v1:
        path, table = seg.tfrecord, seg.v1_index().tables[component]
        if required and table.num_rows == 0 and component != "lidar_box":
            raise SourceError(f"{path}: segment {seg.name} has no {component} data")
        names = table.schema.names
    else:
        path = seg.components.get(component)
        names = component_columns(seg, component)
        if names is None:
            if not required:
                return None
            raise SourceError(
                f"segment {seg.name}: component {component} is missing (expected "
                f"{seg.split}/{component}/{seg.name}.parquet)"
            )
    missing = [c for c in columns if c not in names]
    if missing:
        raise SourceError(f"{path}: segment {seg.name} lacks column(s) {', '.join(missing)}")
    try:
        if seg.v1:
            table = table.select(list(columns))
        else:
            table = pq.read_table(path, columns=list(columns))
        out = {}
        for name, cast in columns.items():
            col = table.column(name)
            if cast is not None and not col.type.equals(cast):
                col = col.cast(cast)
            out[name] = col.to_pylist()
    except (OSError, pa.ArrowException, ValueError) as exc:  # damaged pages, bad UTF-8
        raise SourceError(
            f"{path}: unreadable {component} data of segment {seg.name} ({exc})"
        ) from exc
    return out


def as_matrix(values, where: str) -> np.ndarray:
    m = np.asarray(values, dtype=np.float64)
    if m.shape != (16,) or not np.all(np.isfinite(m)):
        raise SourceError(f"{where}: transform is not 16 finite numbers")
    return m.reshape(4, 4)
