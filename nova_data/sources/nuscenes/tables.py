"""The 13 nuScenes tables of a version folder: small ones in memory, large ones indexed.

Small tables (scene, log, sensor, calibrated_sensor, category, attribute, visibility,
map, instance, sample) are loaded as token -> record dicts. sample_data, ego_pose and
sample_annotation are :class:`JsonTable` byte-offset indexes, so memory is bounded by
one scene plus compact indexes even for trainval (2.6 M sample_data rows).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from nova_data.errors import SourceError
from nova_data.sources.nuscenes.json_index import JsonTable, iter_json_array

__all__ = ["TABLES", "NuScenesTables"]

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
_INDEXED = {
    "sample_data": ("sample_token", "calibrated_sensor_token", "is_key_frame"),
    "ego_pose": (),
    "sample_annotation": ("sample_token",),
}


class NuScenesTables:
    """Tables of ``<dataroot>/<version>``; a missing table raises SourceError naming it."""

    def __init__(self, dataroot: Path, version: str) -> None:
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
            if name in _INDEXED:
                continue
            rows: dict[str, dict[str, Any]] = {}
            for offset, _, rec in iter_json_array(self.folder / f"{name}.json"):
                token = rec.get("token")
                if token is None:
                    raise SourceError(
                        f"{self.folder / name}.json: record at byte {offset} has no token"
                    )
                rows[token] = rec
            self.small[name] = rows
        self.indexed = {
            name: JsonTable(self.folder / f"{name}.json", keys) for name, keys in _INDEXED.items()
        }
        self.channel_of_calib = {
            token: self.get("sensor", rec["sensor_token"], referrer=f"calibrated_sensor {token}")[
                "channel"
            ]
            for token, rec in self.small["calibrated_sensor"].items()
        }

    def get(self, table: str, token: str, *, referrer: str = "") -> dict[str, Any]:
        """One record by token; a dangling token raises SourceError naming both ends."""
        if table in self.indexed:
            return self.indexed[table].get(token, referrer=referrer)
        try:
            return self.small[table][token]
        except KeyError:
            via = f" (referenced by {referrer})" if referrer else ""
            raise SourceError(
                f"{self.folder / table}.json: no record with token {token!r}{via}"
            ) from None

    def sample_data_of(self, sample_token: str) -> list[dict[str, Any]]:
        return self.indexed["sample_data"].rows_where("sample_token", sample_token)

    def annotations_of(self, sample_token: str) -> list[dict[str, Any]]:
        return self.indexed["sample_annotation"].rows_where("sample_token", sample_token)


def read_json(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise SourceError(f"{path}: file is missing") from None
    except json.JSONDecodeError as exc:
        raise SourceError(f"{path}: invalid JSON ({exc.msg} at line {exc.lineno})") from exc
