"""An AV2 LiDAR sweep (``sensors/lidar/<ts>.feather``): both VLP-32C units merged,
motion-compensated to the sweep's timestamp and given in the ego frame, as the dataset
provides them. Coordinates are stored as float16 (about 1 mm at 1-2 m, 12.5 cm beyond
128 m) and read as float64, as av2's ``Sweep.from_feather`` does."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from nova_data.errors import SourceError
from nova_data.sources.av2.tables import read_table

__all__ = ["UP_LIDAR_LASERS", "Sweep", "read_sweep"]

UP_LIDAR_LASERS = range(0, 32)  # laser_number 0-31: up_lidar; 32-63: down_lidar


@dataclass(frozen=True)
class Sweep:
    """``timestamp_ns`` (the file's, the sweep's start); (N, 3) float64 ``xyz`` m, ego
    frame; (N,) uint8 ``intensity`` 0-255 and ``laser_number`` 0-63; (N,) int32
    ``offset_ns`` from the sweep's start."""

    timestamp_ns: int
    xyz: NDArray[np.float64]
    intensity: NDArray[np.uint8]
    laser_number: NDArray[np.uint8]
    offset_ns: NDArray[np.int32]


def read_sweep(path: Path) -> Sweep:
    """The sweep at ``path`` (named by its timestamp); SourceError names the file."""
    path = Path(path)
    if not path.stem.isdigit():
        raise SourceError(f"{path}: a sweep is named by its nanosecond timestamp")
    cols = {"x": "halffloat", "y": "halffloat", "z": "halffloat", "intensity": "uint8"}
    cols |= {"laser_number": "uint8", "offset_ns": "int32"}
    t = read_table(path, cols)
    if np.any(t["laser_number"] > 63):
        raise SourceError(f"{path}: a laser_number above 63 (two 32-beam units)")
    xyz = np.stack([t["x"], t["y"], t["z"]], axis=1).astype(np.float64)
    return Sweep(int(path.stem), xyz, t["intensity"], t["laser_number"], t["offset_ns"])
