"""Discovery and reading of Waymo v2 Parquet components (pyarrow only).

Layout: ``<root>/<split>/<component>/<segment>.parquet``. Columns are selected by name and
cast defensively (real files mix float32 and float64); unknown columns are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.errors import SourceError

__all__ = ["REQUIRED", "Segment", "discover", "read_columns"]

REQUIRED = ("camera_image", "camera_calibration", "lidar", "lidar_calibration", "vehicle_pose")
OPTIONAL = ("lidar_pose", "lidar_box", "stats")


@dataclass
class Segment:
    name: str
    split: str
    components: dict[str, Path] = field(default_factory=dict)
    tfrecord: Path | None = None


def discover(root: Path) -> dict[str, Segment]:
    """Segments under ``root`` by context name, with their component files and TFRecord."""
    root = Path(root)
    segments: dict[str, Segment] = {}
    for path in sorted(root.glob("*/*/*.parquet")):
        split, component = path.parent.parent.name, path.parent.name
        seg = segments.setdefault(path.stem, Segment(path.stem, split))
        seg.components[component] = path
    for path in sorted(root.rglob("*.tfrecord*")):
        for name, seg in segments.items():
            if name in path.name:
                seg.tfrecord = path
    return segments


def read_columns(
    seg: Segment, component: str, columns: dict[str, pa.DataType | None], *, required: bool = True
) -> dict[str, list] | None:
    """Named columns of one component as Python lists (cast to the given type when set).

    Raises SourceError naming the file and segment for a missing file or column.
    """
    path = seg.components.get(component)
    if path is None:
        if not required:
            return None
        raise SourceError(
            f"segment {seg.name}: component {component} is missing (expected "
            f"{seg.split}/{component}/{seg.name}.parquet)"
        )
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise SourceError(f"{path}: unreadable Parquet for segment {seg.name} ({exc})") from exc
    missing = [c for c in columns if c not in schema.names]
    if missing:
        raise SourceError(f"{path}: segment {seg.name} lacks column(s) {', '.join(missing)}")
    table = pq.read_table(path, columns=list(columns))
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
