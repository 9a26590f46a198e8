"""The 13 nuScenes tables of a version folder: small ones in memory, large ones indexed.

Small tables (scene, log, sensor, calibrated_sensor, category, attribute, visibility,
map) are decoded into token -> record dicts. sample, instance, sample_data, ego_pose and
sample_annotation are found through the cached :class:`TableIndex` and each record is
read from its JSON file by byte offset when asked for, so a process holds the index's
mapped pages and the records of the scene it converts, whatever the tables' size.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from nova_data.errors import SourceError
from nova_data.sources.nuscenes.json_chunks import decode_json_file, decode_record
from nova_data.sources.nuscenes.table_index import INDEXED, TableIndex
from nova_data.storage.cache_dir import cache_root

__all__ = ["TABLES", "NuScenesTables", "read_json"]

TABLES = (
    "attribute",
    "calibrated_sensor",
    "category",
    "ego_pose",
    "instance",
    "log",
    "map",
    "sample",
    "sample_annotation",
    "sample_data",
    "scene",
    "sensor",
    "visibility",
)


class NuScenesTables:
    """Tables of ``<dataroot>/<version>``; a missing table raises SourceError naming it.

    ``index_cache``: the cache folder of the table index (default
    :func:`nova_data.storage.cache_dir.cache_root`); ``fingerprint``: ``quick`` or ``full`` (see
    :mod:`nova_data.sources.nuscenes.table_index`); ``index_verified``: the index's
    ``stamps`` as another process of the same build verified them (TableIndex.open).
    """

    def __init__(
        self,
        dataroot: Path,
        version: str,
        *,
        index_cache: Path | None = None,
        fingerprint: str = "quick",
        index_verified: dict[str, list[int]] | None = None,
    ) -> None:
        self.folder = Path(dataroot) / version
        if not self.folder.is_dir():
            raise SourceError(f"{self.folder}: no such nuScenes version folder")
        missing = [t for t in TABLES if not (self.folder / f"{t}.json").is_file()]
        if missing:
            raise SourceError(
                f"{self.folder}: missing table(s) {', '.join(f'{m}.json' for m in missing)}"
            )
        self.small: dict[str, dict[str, dict[str, Any]]] = {}
        for name in TABLES:
            if name not in INDEXED:
                self.small[name] = self._load_small(name)
        self.index = TableIndex.open(
            self.folder, cache_root(index_cache), fingerprint, verified=index_verified
        )
        self._files: dict[str, Any] = {}
        self.channel_of_calib = {
            token: self.get("sensor", rec["sensor_token"], referrer=f"calibrated_sensor {token}")[
                "channel"
            ]
            for token, rec in self.small["calibrated_sensor"].items()
        }
        # Channel of each row of the index's sorted calibrated_sensor tokens.
        channels = np.full(self.index.rows("calibrated_sensor"), "", dtype=object)
        tokens = list(self.channel_of_calib)
        rows = self.index.find_whole("calibrated_sensor", tokens)
        if len(rows) and rows.min() < 0:  # the index was built from this very table
            missing = tokens[int(np.argmin(rows))]
            raise SourceError(
                f"{self.folder}/calibrated_sensor.json: token {missing} is not in the table "
                f"index ({self.index.path}); rerun with --index-fingerprint full"
            )
        channels[rows] = list(self.channel_of_calib.values())
        self._channel_of_row = channels

    def _load_small(self, name: str) -> dict[str, dict[str, Any]]:
        path = self.folder / f"{name}.json"
        rows = decode_json_file(path)
        if not isinstance(rows, list):
            raise SourceError(f"{path}: expected a JSON array of records")
        table: dict[str, dict[str, Any]] = {}
        for i, rec in enumerate(rows):
            if not isinstance(rec, dict) or not isinstance(rec.get("token"), str):
                raise SourceError(f"{path}: record {i} is not an object with a token")
            table[rec["token"]] = Record(rec, f"{path}: record {rec['token']}")
        return table

    def _read(self, table: str, row: int, token: str) -> dict[str, Any]:
        offset, length = self.index.span(table, row)
        fh = self._files.get(table)
        if fh is None:
            fh = self._files[table] = open(self.folder / f"{table}.json", "rb")  # noqa: SIM115
        fh.seek(offset)
        raw = fh.read(length)
        try:
            rec = decode_record(raw)
        except ValueError:
            rec = None
        if not isinstance(rec, dict) or rec.get("token") != token:
            raise SourceError(
                f"{self.folder / table}.json: the record of token {token} is not at byte "
                f"{offset} where the table index has it: the file changed after it was "
                f"indexed ({self.index.path}); rerun with --index-fingerprint full"
            )
        return Record(rec, f"{self.folder / table}.json: record {token}")

    def get(self, table: str, token: str, *, referrer: str = "") -> dict[str, Any]:
        """One record by token; a dangling token raises SourceError naming both ends."""
        if table in INDEXED:
            row = self.index.find(table, token)
            if row is not None:
                return self._read(table, row, token)
        elif token in self.small[table]:
            return self.small[table][token]
        via = f" (referenced by {referrer})" if referrer else ""
        raise SourceError(f"{self.folder / table}.json: no record with token {token!r}{via}")

    def _of_sample(self, table: str, sample_token: str, rows_filter=None) -> list[dict[str, Any]]:
        sample_row = self.index.find("sample", sample_token)
        if sample_row is None:
            raise SourceError(
                f"{self.folder / 'sample'}.json: no record with token {sample_token!r}"
            )
        rows = self.index.of_sample(table, sample_row)
        if rows_filter is not None:
            rows = rows[rows_filter(rows)]
        tokens = self.index.tokens(table, rows)
        return [self._read(table, int(r), t) for r, t in zip(rows, tokens)]

    def sample_data_of(
        self, sample_token: str, channels: Iterable[str] | None = None
    ) -> list[dict[str, Any]]:
        """The sample_data records of a sample (key frames and sweeps), in token order;
        ``channels``: only those of these sensor channels."""
        if channels is None:
            return self._of_sample("sample_data", sample_token)
        wanted = set(channels)

        def keep(rows: np.ndarray) -> np.ndarray:
            calib = self.index.calibration_row(rows)
            return np.array(
                [c >= 0 and self._channel_of_row[c] in wanted for c in calib], dtype=bool
            ).reshape(-1)

        return self._of_sample("sample_data", sample_token, keep)

    def annotations_of(self, sample_token: str) -> list[dict[str, Any]]:
        """The sample_annotation records of a sample, in token order."""
        return self._of_sample("sample_annotation", sample_token)

    def close(self) -> None:
        for fh in self._files.values():
            fh.close()
        self._files.clear()


def read_json(path: Path) -> Any:
    """A whole JSON file (CAN bus, map expansion); SourceError names the file."""
    try:
        return json.loads(Path(path).read_bytes())
    except FileNotFoundError:
        raise SourceError(f"{path}: file is missing") from None
    except json.JSONDecodeError as exc:
        raise SourceError(f"{path}: invalid JSON ({exc.msg} at line {exc.lineno})") from exc
    except (UnicodeDecodeError, ValueError) as exc:
        raise SourceError(f"{path}: not valid UTF-8 JSON ({exc})") from exc


class Record(dict):
    """A table record: a dict whose missing field raises SourceError naming the table and
    the record's token (a raw KeyError would name neither)."""

    __slots__ = ("where",)

    def __init__(self, data: dict[str, Any], where: str) -> None:
        super().__init__(data)
        self.where = where

    def __missing__(self, key: str) -> Any:
        raise SourceError(f"{self.where}: no field {key!r}")
