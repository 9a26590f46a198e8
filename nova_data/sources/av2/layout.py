"""An Argoverse 2 Sensor root: its logs, each log's split, city and sensor files.

A root holds split folders (``train``, ``val``, ``test``), itself or under ``sensor/``,
or is one; a log folder is ``<split>/<log_id>`` with ``city_SE3_egovehicle.feather``. The
city is the map archive's: ``map/log_map_archive_<log_id>____<CITY>_city_<n>.json``.
Sensor files are named by their nanosecond timestamp: ``sensors/lidar/<ts>.feather``,
``sensors/cameras/<camera>/<ts>.jpg``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from nova_data.errors import SourceError

__all__ = ["SPLITS", "AV2Log", "find_logs"]

SPLITS = ("train", "val", "test")
_POSES = "city_SE3_egovehicle.feather"


@dataclass(frozen=True)
class AV2Log:
    """One log folder: ``path``, its ``split`` (the folder's), ``log_id`` and ``city``
    (three letters, from the map archive's name) and ``map_path`` (the archive); a log
    whose map folder does not name one has ``problem`` set instead (city "", no path), so
    that it fails alone when it is read (:meth:`require_map`)."""

    path: Path
    split: str
    log_id: str
    city: str
    map_path: Path | None
    problem: str | None = None

    def require_map(self) -> Path:
        """The map archive; SourceError with the problem the log was found with."""
        if self.map_path is None:
            raise SourceError(self.problem or f"{self.path}: no map archive")
        return self.map_path

    def sweep_times_ns(self) -> NDArray[np.int64]:
        """(S,) int64 the LiDAR sweeps' timestamps (ns, sorted)."""
        return _stamps(self.path / "sensors" / "lidar", ".feather", self.path)

    def sweep_path(self, timestamp_ns: int) -> Path:
        return self.path / "sensors" / "lidar" / f"{int(timestamp_ns)}.feather"

    def camera_times_ns(self, camera: str) -> NDArray[np.int64]:
        """(I,) int64 one camera's image timestamps (ns, sorted); empty without images."""
        folder = self.path / "sensors" / "cameras" / camera
        return _stamps(folder, ".jpg", self.path) if folder.is_dir() else np.zeros(0, np.int64)


def _stamps(folder: Path, suffix: str, log: Path) -> NDArray[np.int64]:
    if not folder.is_dir():
        raise SourceError(f"{log}: no {folder.relative_to(log)} folder")
    out = []
    for p in folder.iterdir():
        if p.suffix != suffix:
            continue
        if not p.stem.isdigit():
            raise SourceError(f"{p}: not named by a nanosecond timestamp")
        out.append(int(p.stem))
    return np.array(sorted(out), np.int64)


def _city(log_dir: Path) -> tuple[str, Path]:
    archives = sorted((log_dir / "map").glob("log_map_archive_*.json"))
    if len(archives) != 1:
        raise SourceError(f"{log_dir / 'map'}: {len(archives)} log_map_archive_*.json, not one")
    name = archives[0].stem
    if "____" not in name:
        raise SourceError(f"{archives[0]}: no '____<CITY>' in the name")
    return name.split("____", 1)[1].split("_", 1)[0], archives[0]


def find_logs(root: Path) -> list[AV2Log]:
    """Every log under ``root`` (split folders in ``root`` or ``root/sensor``, or ``root``
    a split folder), by split then log id. Raises SourceError naming the root when it
    holds none; a log without exactly one well-named map archive is listed with its
    ``problem``."""
    root = Path(root)
    base = root / "sensor" if (root / "sensor").is_dir() else root
    # A split folder itself (``.../sensor/val``) holds that split's logs.
    folders = [(root.name, root)] if root.name in SPLITS else [(s, base / s) for s in SPLITS]
    logs = []
    for split, folder in folders:
        if not folder.is_dir():
            continue
        for log_dir in sorted(p for p in folder.iterdir() if (p / _POSES).is_file()):
            try:
                city, archive = _city(log_dir)
            except SourceError as exc:
                logs.append(AV2Log(log_dir, split, log_dir.name, "", None, str(exc)))
                continue
            logs.append(AV2Log(log_dir, split, log_dir.name, city, archive))
    if not logs:
        raise SourceError(f"{root}: no Argoverse 2 log (<split>/<log_id>/{_POSES})")
    return logs
