"""Discovery and reading of Waymo segments: v2 Parquet components or v1 TFRecords.

v2 layout: ``<root>/<split>/<component>/<segment>.parquet``. v1: ``segment-<name>*.tfrecord``
anywhere under the root (the split is the nearest training / validation / testing folder).
A TFRecord whose name contains a v2 segment's name gives that segment its map; a TFRecord
with no v2 components is a full v1 segment, decoded into the same component tables
(:mod:`nova_data.sources.waymo.v1_frames`). Columns are selected by name and cast
defensively (real files mix float32 and float64); unknown columns are ignored.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.errors import SourceError
from nova_data.sources.waymo.v1_frames import V1Components, V1Index, read_v1_index

__all__ = [
    "ComponentTables",
    "ParquetComponents",
    "Segment",
    "component_columns",
    "discover",
    "read_columns",
]

log = logging.getLogger(__name__)


class ComponentTables(Protocol):
    """One segment's component tables, however they are stored: v2 Parquet files
    (:class:`ParquetComponents`) or a v1 TFRecord decoded into the same tables
    (:class:`nova_data.sources.waymo.v1_frames.V1Components`)."""

    def where(self, component: str) -> Path | None:
        """The file the component is read from (for messages), None when there is none."""

    def names(self, component: str, *, required: bool) -> list[str] | None:
        """The component's column names; None when the segment lacks it and it is not
        ``required``; SourceError naming the file when it is required and absent."""

    def read(self, component: str, columns: list[str]) -> pa.Table:
        """The named columns of the component."""


class ParquetComponents:
    """A v2 segment: one Parquet file per component (``<split>/<component>/<name>.parquet``)."""

    def __init__(self, seg: Segment) -> None:
        self.seg = seg

    def where(self, component: str) -> Path | None:
        return self.seg.components.get(component)

    def names(self, component: str, *, required: bool) -> list[str] | None:
        path = self.seg.components.get(component)
        if path is None:
            if not required:
                return None
            raise SourceError(
                f"segment {self.seg.name}: component {component} is missing (expected "
                f"{self.seg.split}/{component}/{self.seg.name}.parquet)"
            )
        try:
            return pq.read_schema(path).names
        except (OSError, pa.ArrowException, ValueError) as exc:
            raise SourceError(
                f"{path}: unreadable Parquet for segment {self.seg.name} ({exc})"
            ) from exc

    def read(self, component: str, columns: list[str]) -> pa.Table:
        return pq.read_table(self.seg.components[component], columns=columns)


# A v1 segment file: segment-<name>[_with_camera_labels].tfrecord, also behind a download's
# prefix (individual_files_validation_segment-<name>...), or a bare <name>.tfrecord whose
# name is a context name (<log id>_<start>_<end>, five numbers).
V1_NAME = re.compile(
    r"(?:^|.*_)segment-(?P<name>.+?)(?:_with_camera_labels)?\.tfrecord"
    r"|(?P<bare>\d+_\d+_\d+_\d+_\d+)(?:_with_camera_labels)?\.tfrecord"
)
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

    def tables(self) -> ComponentTables:
        """The segment's component tables (its TFRecord's, for a v1 segment)."""
        if self.v1:
            return V1Components(self.v1_index(), self.tfrecord, self.name)
        return ParquetComponents(self)

    def v1_index(self) -> V1Index:
        """The v1 segment's index (read once, on first use)."""
        if self._v1_index is None:
            self._v1_index = read_v1_index(self.tfrecord, self.name)
        return self._v1_index

    def release(self) -> None:
        """Drop the v1 index (memory is per segment, not per dataset)."""
        self._v1_index = None


def _v1_split(path: Path) -> str:
    """A v1 file's split: the nearest folder named training / validation / testing
    (``_NNNN`` suffix allowed), else one the file name's download prefix names."""
    for part in reversed(path.parts[:-1]):
        if part.split("_")[0] in V1_SPLITS:
            return part.split("_")[0]
    return next((s for s in V1_SPLITS if f"{s}_segment-" in path.name), "")


def discover(root: Path) -> dict[str, Segment]:
    """Segments under ``root`` by context name, with their component files and TFRecord.
    A segment found twice (a component in two folders, two TFRecords of one segment) is a
    SourceError naming both files: which one is the segment cannot be told."""
    root = Path(root)
    segments: dict[str, Segment] = {}
    for path in sorted(root.glob("*/*/*.parquet")):
        split, component = path.parent.parent.name, path.parent.name
        seg = segments.setdefault(path.stem, Segment(path.stem, split))
        if component in seg.components:
            raise SourceError(
                f"segment {path.stem}: found twice: {seg.components[component]} and {path}"
            )
        seg.components[component] = path
    v2 = set(segments)
    for path in sorted(root.rglob("*.tfrecord*")):
        matched = [segments[name] for name in v2 if name in path.name]
        m = V1_NAME.fullmatch(path.name)
        name = None if m is None else m["name"] or m["bare"]
        for seg in matched or ([segments[name]] if name in segments else []):
            if seg.tfrecord is not None:
                raise SourceError(f"segment {seg.name}: found twice: {seg.tfrecord} and {path}")
            seg.tfrecord = path
        if not matched and name is not None and name not in segments:
            segments[name] = Segment(name, _v1_split(path), tfrecord=path, v1=True)
        elif not matched and name is None:
            log.warning("%s: not named as a Waymo segment (segment-<name>.tfrecord); skipped", path)
    return segments


def component_columns(seg: Segment, component: str) -> list[str] | None:
    """Column names of one component, or None when the segment has no such file."""
    return seg.tables().names(component, required=False)


def read_columns(
    seg: Segment, component: str, columns: dict[str, pa.DataType | None], *, required: bool = True
) -> dict[str, list] | None:
    """Named columns of one component as Python lists (cast to the given type when set).

    Raises SourceError naming the file and segment for a missing file or column.
    """
    tables = seg.tables()
    names = tables.names(component, required=required)
    if names is None:
        return None
    path = tables.where(component)
    missing = [c for c in columns if c not in names]
    if missing:
        raise SourceError(f"{path}: segment {seg.name} lacks column(s) {', '.join(missing)}")
    try:
        table = tables.read(component, list(columns))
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
