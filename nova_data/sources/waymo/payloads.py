"""A Waymo segment's per-frame sensor payloads, read one frame at a time.

Decoded whole, a 20 s segment's TOP range images and per-pixel poses are about 1.4 GB
(64 x 2650 x 4 and x 6 float32 per frame, 199 frames), and its five cameras' JPEGs
several hundred MB more. The source therefore reads only small columns up front (keys,
poses, calibration, boxes) and fetches a frame's JPEG of the camera records use, its TOP
range image and pixel
poses when that frame's record is built (:class:`nova_data.log_objects.Deferred`).

v2: :class:`RowFetcher` reads the payload columns of a component file forward in small
batches, row group by row group (records are built in time order, the files' row order),
so each row is decoded once and a worker holds one batch. v1: each frame's record is
re-read at the byte offset the index pass noted and only that camera's image or TOP laser
is
decoded.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from nova_data.errors import SourceError
from nova_data.formats.tfrecord import read_record_at
from nova_data.sources.waymo.columns import CAM, LID, TopScan
from nova_data.sources.waymo.components import Segment
from nova_data.sources.waymo.v1_frames import camera_jpeg, top_scan

__all__ = ["RowFetcher", "TopScan", "V1Payloads", "V2Payloads", "open_payloads"]

RI_VALUES, RI_SHAPE = LID + "range_image_return1.values", LID + "range_image_return1.shape"
PIXEL_POSE = "[LiDARPoseComponent].range_image_return1.values"


class RowFetcher:
    """Rows of one Parquet file by row number, read in batches of ``batch_rows``.

    Each row group is read by its own forward iterator (one iterator over the whole file
    keeps growing buffers, ~0.1 MB per range image); a row behind the current batch, or in
    another row group, opens its row group afresh. In-order access decodes each row once
    and holds one batch.
    """

    def __init__(self, path: Path, columns: list[str], batch_rows: int = 4) -> None:
        self.path = Path(path)
        try:
            self._file = pq.ParquetFile(self.path, buffer_size=1 << 20)  # stream column chunks
        except (OSError, pa.ArrowException, ValueError) as exc:
            raise SourceError(f"{self.path}: unreadable Parquet ({exc})") from exc
        meta = self._file.metadata
        sizes = [meta.row_group(i).num_rows for i in range(meta.num_row_groups)]
        self._starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int).tolist()
        self._columns, self._batch_rows = columns, batch_rows
        self._group = -1
        self._batches: Iterator[pa.RecordBatch] | None = None
        self._batch: pa.RecordBatch | None = None
        self._batch_start = self._next_start = 0

    def row(self, row: int) -> pa.RecordBatch:
        """Row ``row`` (from 0) as a one-row batch of the fetcher's columns."""
        if not 0 <= row < self._starts[-1]:
            raise SourceError(f"{self.path}: no row {row} ({self._starts[-1]} rows)")
        b = self._batch
        if b is not None and self._batch_start <= row < self._batch_start + b.num_rows:
            return b.slice(row - self._batch_start, 1)
        group = bisect_right(self._starts, row) - 1
        if group != self._group or row < self._next_start:
            self._batch = None  # let the previous batch go before reading the next
            self._batches = self._file.iter_batches(
                batch_size=self._batch_rows,
                row_groups=[group],
                columns=self._columns,
                use_threads=False,
            )
            self._group, self._next_start = group, self._starts[group]
        while True:
            try:
                b = next(self._batches, None)
            except (OSError, pa.ArrowException, ValueError) as exc:  # a damaged page
                raise SourceError(f"{self.path}: row group {group} unreadable ({exc})") from exc
            if b is None:
                raise SourceError(f"{self.path}: row group {group} ended before row {row}")
            self._batch, self._batch_start = b, self._next_start
            self._next_start += b.num_rows
            if row < self._next_start:
                return b.slice(row - self._batch_start, 1)


def _floats(batch: pa.RecordBatch, name: str) -> np.ndarray | None:
    """The one row's float list as a float32 array (a copy: the batch can then go)."""
    col = batch.column(name)
    if col.null_count:
        return None
    values = col.flatten()
    if not values.type.equals(pa.float32()):
        values = values.cast(pa.float32())
    return np.array(values.to_numpy(zero_copy_only=False), np.float32)


class V2Payloads:
    """One camera's JPEGs and TOP scans of a v2 segment, fetched by frame timestamp.

    ``image_rows`` / ``lidar_rows`` / ``pose_rows``: timestamp -> row number of the
    camera's image, the TOP range image and the TOP pixel poses in their component files.
    """

    def __init__(
        self,
        seg: Segment,
        image_rows: dict[int, int],
        lidar_rows: dict[int, int],
        pose_rows: dict[int, int],
    ) -> None:
        self._rows = (image_rows, lidar_rows, pose_rows)
        self._images = RowFetcher(seg.components["camera_image"], [CAM + "image"])
        self._lidar = RowFetcher(seg.components["lidar"], [RI_VALUES, RI_SHAPE], batch_rows=2)
        self._poses = (
            RowFetcher(seg.components["lidar_pose"], [PIXEL_POSE], batch_rows=2)
            if pose_rows
            else None
        )

    def camera_jpeg(self, t: int) -> bytes:
        return self._images.row(self._rows[0][t]).column(0)[0].as_py()

    def top(self, t: int) -> TopScan:
        batch = self._lidar.row(self._rows[1][t])
        shape = batch.column(RI_SHAPE)[0].as_py()
        pose_row = self._rows[2].get(t)
        pp = None
        if self._poses is not None and pose_row is not None:
            pp = _floats(self._poses.row(pose_row), PIXEL_POSE)
        return _floats(batch, RI_VALUES), shape, pp


class V1Payloads:
    """One camera's JPEGs and TOP scans of a v1 segment, by frame timestamp.

    ``frames``: timestamp -> (byte offset of the frame's record, frame index); ``camera``:
    CameraName. The last record read is kept, so a frame's image and scan cost one read.
    """

    def __init__(self, seg: Segment, frames: dict[int, tuple[int, int]], camera: int) -> None:
        self.seg, self._frames, self._camera = seg, frames, camera
        self._last: tuple[int, bytes] | None = None

    def _record(self, t: int) -> tuple[bytes, str]:
        offset, k = self._frames[t]
        if self._last is None or self._last[0] != offset:
            # The index pass checked the CRCs; the pure-Python CRC is too slow to redo.
            self._last = (offset, read_record_at(self.seg.tfrecord, offset, verify=False))
        return self._last[1], f"{self.seg.tfrecord} segment {self.seg.name} frame {k}"

    def camera_jpeg(self, t: int) -> bytes:
        return camera_jpeg(*self._record(t), self._camera)

    def top(self, t: int) -> TopScan:
        return top_scan(*self._record(t))


def open_payloads(seg: Segment, camera: int, **rows: dict[int, int]) -> V1Payloads | V2Payloads:
    """The payload reader of ``seg`` for camera ``camera`` (CameraName; v1: from its index;
    v2: from the given row maps, whose image rows are that camera's)."""
    if seg.v1:
        return V1Payloads(seg, seg.v1_index().frames, camera)
    return V2Payloads(seg, rows["image_rows"], rows["lidar_rows"], rows["pose_rows"])
