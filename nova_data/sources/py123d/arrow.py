"""py123d's files: Arrow IPC *files* (``pa.ipc.open_file``), every column prefixed with
the modality key (``camera.pcam_f0.timestamp_us``), the file's metadata msgpack under the
schema metadata key ``b"metadata"``, numpy arrays inside msgpack as maps with
``__ndarray__``, ``dtype``, ``shape`` and ``data`` (msgpack-numpy's layout)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pyarrow as pa

from nova_data.errors import SourceError

__all__ = ["ModalityFile", "decode_features", "read_modality"]


def decode_features(blob: bytes, where: str) -> dict[str, Any]:
    """A msgpack map (a map object's features, a file's metadata), numpy arrays decoded;
    SourceError naming ``where`` when it does not parse."""
    try:
        raw = msgspec.msgpack.decode(blob)
    except msgspec.DecodeError as exc:
        raise SourceError(f"{where}: not msgpack ({exc})") from None
    if not isinstance(raw, dict):
        raise SourceError(f"{where}: msgpack holds {type(raw).__name__}, not a map")
    return {str(k): _arrays(v, where) for k, v in raw.items()}


def _arrays(value: Any, where: str) -> Any:
    if isinstance(value, dict):
        keys = {k.decode() if isinstance(k, bytes) else k: v for k, v in value.items()}
        if keys.get("__ndarray__") is True:
            dtype = keys["dtype"].decode() if isinstance(keys["dtype"], bytes) else keys["dtype"]
            try:
                return np.frombuffer(keys["data"], np.dtype(dtype)).reshape(keys["shape"])
            except (TypeError, ValueError) as exc:
                raise SourceError(f"{where}: an array that does not decode ({exc})") from None
        return {k: _arrays(v, where) for k, v in keys.items()}
    if isinstance(value, list):
        return [_arrays(v, where) for v in value]
    return value


class ModalityFile:
    """One ``<key>.arrow`` file: ``table`` (column names without the key's prefix) and
    ``metadata`` (decoded). SourceError names the file when it is not an Arrow IPC file
    or lacks a column asked for."""

    def __init__(self, path: Path, key: str) -> None:
        self.path, self.key = Path(path), key
        try:
            table = pa.ipc.open_file(pa.memory_map(str(self.path))).read_all()
        except (OSError, pa.ArrowInvalid) as exc:
            raise SourceError(f"{self.path}: not a readable Arrow IPC file ({exc})") from None
        prefix = f"{key}."
        names = [n[len(prefix) :] if n.startswith(prefix) else n for n in table.column_names]
        self.table = table.rename_columns(names)
        blob = (table.schema.metadata or {}).get(b"metadata")
        self.metadata = decode_features(blob, f"{self.path} metadata") if blob else {}

    @property
    def rows(self) -> int:
        return self.table.num_rows

    def column(self, name: str, kind: str | None = None) -> pa.ChunkedArray:
        """Column ``name``; with ``kind``, its Arrow type must start so (e.g. "int64",
        "fixed_size_list")."""
        if name not in self.table.column_names:
            raise SourceError(f"{self.path}: no column {self.key}.{name}")
        col = self.table.column(name)
        if kind is not None and not str(col.type).startswith(kind):
            raise SourceError(f"{self.path}: column {self.key}.{name} is {col.type}, not {kind}")
        return col

    def floats(self, name: str, width: int) -> np.ndarray:
        """(rows, width) float64 of a fixed_size_list<double>[width] column, finite."""
        col = self.column(name, "fixed_size_list")
        if col.null_count:
            raise SourceError(f"{self.path}: column {self.key}.{name} has nulls")
        values = np.asarray(col.combine_chunks().flatten(), np.float64).reshape(-1, width)
        if len(values) != self.rows:
            raise SourceError(f"{self.path}: column {self.key}.{name} is not [{width}] wide")
        if not np.isfinite(values).all():
            row = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
            raise SourceError(f"{self.path}: column {self.key}.{name} row {row} is not finite")
        return values

    def ints(self, name: str) -> np.ndarray:
        """(rows,) int64 of an integer column without nulls."""
        col = self.column(name, "int")
        if col.null_count:
            raise SourceError(f"{self.path}: column {self.key}.{name} has nulls")
        return np.asarray(col, np.int64)


def read_modality(folder: Path, key: str) -> ModalityFile:
    """``folder/<key>.arrow``; SourceError naming the file when it is missing."""
    path = Path(folder) / f"{key}.arrow"
    if not path.is_file():
        raise SourceError(f"{path}: missing (the log's {key} modality)")
    return ModalityFile(path, key)
