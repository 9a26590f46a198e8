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

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.errors import SourceError

__all__ = ["REQUIRED", "Segment", "discover", "read_columns"]

# Column-name prefixes of the v2 components, and the sensors records use.
CAM, LID = "[CameraImageComponent].", "[LiDARComponent]."
CAL, LCAL = "[CameraCalibrationComponent].", "[LiDARCalibrationComponent]."
BOX = "[LiDARBoxComponent]."
FRONT, TOP = 1, 1  # CameraName.FRONT, LaserName.TOP
INTRINSICS = ("f_u", "f_v", "c_u", "c_v", "k1", "k2", "p1", "p2", "k3")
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
    _v1_tables: dict[str, pa.Table] | None = field(default=None, repr=False)

    def file(self, component: str) -> Path | None:
        """The file a component is read from (the TFRecord for a v1 segment), for errors."""
        return self.tfrecord if self.v1 else self.components.get(component)

    def release(self) -> None:
        """Drop decoded v1 tables (memory is per segment, not per dataset)."""
        self._v1_tables = None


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


def read_columns(
    seg: Segment, component: str, columns: dict[str, pa.DataType | None], *, required: bool = True
) -> dict[str, list] | None:
    """Named columns of one component as Python lists (cast to the given type when set).

    Raises SourceError naming the file and segment for a missing file or column.
    """
    if seg.v1:
        from nova_data.sources.waymo.v1_frames import read_v1_components

        if seg._v1_tables is None:
            seg._v1_tables = read_v1_components(seg.tfrecord, seg.name)
        path, table = seg.tfrecord, seg._v1_tables[component]
        if required and table.num_rows == 0 and component != "lidar_box":
            raise SourceError(f"{path}: segment {seg.name} has no {component} data")
        names = table.schema.names
    else:
        path = seg.components.get(component)
        if path is None:
            if not required:
                return None
            raise SourceError(
                f"segment {seg.name}: component {component} is missing (expected "
                f"{seg.split}/{component}/{seg.name}.parquet)"
            )
        try:
            names = pq.read_schema(path).names
        except (OSError, pa.ArrowInvalid) as exc:
            raise SourceError(f"{path}: unreadable Parquet for segment {seg.name} ({exc})") from exc
    missing = [c for c in columns if c not in names]
    if missing:
        raise SourceError(f"{path}: segment {seg.name} lacks column(s) {', '.join(missing)}")
    table = table.select(list(columns)) if seg.v1 else pq.read_table(path, columns=list(columns))
    out = {}
    for name, cast in columns.items():
        col = table.column(name)
        if cast is not None and not col.type.equals(cast):
            col = col.cast(cast)
        out[name] = _list_arrays(col) if _is_big_list(col.type) else col.to_pylist()
    return out


def _is_big_list(t: pa.DataType) -> bool:
    """Variable-length float lists (range images, pixel poses): kept as numpy, not lists."""
    return pa.types.is_list(t) and pa.types.is_floating(t.value_type)


def _list_arrays(col: pa.ChunkedArray) -> list[np.ndarray | None]:
    arr = col.combine_chunks()
    values = arr.values.to_numpy(zero_copy_only=False)
    offsets = arr.offsets.to_numpy()
    valid = arr.is_valid().to_numpy(zero_copy_only=False)
    return [values[offsets[i] : offsets[i + 1]] if valid[i] else None for i in range(len(arr))]


def as_matrix(values, where: str) -> np.ndarray:
    m = np.asarray(values, dtype=np.float64)
    if m.shape != (16,) or not np.all(np.isfinite(m)):
        raise SourceError(f"{where}: transform is not 16 finite numbers")
    return m.reshape(4, 4)
