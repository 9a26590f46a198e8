"""Grow a small nuScenes-layout dataroot's tables towards v1.0-trainval's row counts.

For benchmarks and memory tests of the table index at real sizes: the seed's scenes stay
as they are (same tokens, same records, byte for byte), and copies of them are appended
with fresh tokens until the tables hold ``fraction`` of trainval's rows. Copies point at
the seed's sensor files, which the new dataroot links to (``samples``, ``sweeps``,
``maps``, ``can_bus`` are symbolic links), so only the tables take space. Copied scenes
get padding rows of the kinds real scenes have more of than the town's (non-key-frame
sample_data with their ego poses, annotations, instances), and every table stays
consistent for the nuScenes devkit: each token a copy refers to exists.

Records are written one per line (``msgspec.json.format(indent=0)``), about the bytes per
record of the real tables.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from nova_data.errors import ConfigError, SourceError
from nova_data.sources.nuscenes.json_chunks import decode_json_file

__all__ = ["TRAINVAL_ROWS", "InflateResult", "inflate_tables"]

# Row counts of nuScenes v1.0-trainval (the devkit's table statistics).
TRAINVAL_ROWS = {
    "scene": 850,
    "sample": 34_149,
    "sample_data": 2_631_083,
    "ego_pose": 2_631_083,
    "sample_annotation": 1_166_187,
    "instance": 64_386,
    "calibrated_sensor": 10_200,
}
_COPIED = ("scene", "sample", "sample_data", "ego_pose", "sample_annotation", "instance")
_SHARED = ("attribute", "category", "log", "map", "sensor", "visibility")
_LINKED = ("samples", "sweeps", "maps", "can_bus")


@dataclass(frozen=True)
class InflateResult:
    root: Path
    rows: dict[str, int]  # rows of each table written
    json_bytes: int  # bytes of all 13 tables


def _fresh(token: str, copy: int, salt: str = "") -> str:
    return hashlib.md5(f"{copy}:{salt}:{token}".encode()).hexdigest()


class _ArrayWriter:
    """A JSON array written record by record."""

    def __init__(self, path: Path) -> None:
        self.fh = open(path, "wb")  # noqa: SIM115 - closed by close()
        self.fh.write(b"[\n")
        self.rows = 0

    def write(self, record: dict[str, Any]) -> None:
        if self.rows:
            self.fh.write(b",\n")
        self.fh.write(msgspec.json.format(msgspec.json.encode(record), indent=0))
        self.rows += 1

    def close(self) -> None:
        self.fh.write(b"\n]")
        self.fh.close()


def _remap(value: Any, tokens: dict[str, str]) -> Any:
    if isinstance(value, str):
        return tokens.get(value, value)
    if isinstance(value, list):
        return [_remap(v, tokens) for v in value]
    if isinstance(value, dict):
        return {k: _remap(v, tokens) for k, v in value.items()}
    return value


def inflate_tables(
    seed_root: Path, out_root: Path, fraction: float, version: str = "v1.0-mini"
) -> InflateResult:
    """Write ``out_root``: the seed's ``version`` tables grown to ``fraction`` of trainval.

    ``fraction`` in (0, 1]: 1.0 gives 850 scenes and 2.6 M sample_data rows (about 2.6 GB
    of JSON). The version folder keeps the seed's name, so a build of the seed's scenes
    from either dataroot gives the same records.
    """
    if not 0 < fraction <= 1:
        raise ConfigError(f"fraction: {fraction} is not in (0, 1]")
    seed = Path(seed_root) / version
    tables = {p.stem: decode_json_file(p) for p in sorted(seed.glob("*.json"))}
    missing = [t for t in (*_COPIED, *_SHARED, "calibrated_sensor") if t not in tables]
    if missing:
        raise SourceError(f"{seed}: missing table(s) {missing}")
    out = Path(out_root)
    if out.exists():
        raise ConfigError(f"{out}: already exists")
    (out / version).mkdir(parents=True)
    for name in _LINKED:
        if (Path(seed_root) / name).exists():
            os.symlink((Path(seed_root) / name).resolve(), out / name)
    for name in _SHARED:
        shutil.copyfile(seed / f"{name}.json", out / version / f"{name}.json")
    seeds = len(tables["scene"])
    copies = max(round(TRAINVAL_ROWS["scene"] * fraction) - seeds, 0)
    # Padding per copy so that the copied tables reach the target rows.
    pads = {}
    for table in ("sample_data", "sample_annotation", "instance"):
        target = TRAINVAL_ROWS[table] * fraction
        grown = len(tables[table]) * (1 + copies / max(seeds, 1))
        pads[table] = max(int((target - grown) / max(copies, 1)), 0) if copies else 0
    calib_copies = max(
        round(TRAINVAL_ROWS["calibrated_sensor"] * fraction / len(tables["calibrated_sensor"])) - 1,
        0,
    )
    writers = {
        t: _ArrayWriter(out / version / f"{t}.json") for t in (*_COPIED, "calibrated_sensor")
    }
    try:
        for table in writers:
            for rec in tables[table]:
                writers[table].write(rec)
        for copy in range(calib_copies):
            for rec in tables["calibrated_sensor"]:
                writers["calibrated_sensor"].write({**rec, "token": _fresh(rec["token"], copy)})
        for copy in range(copies):
            for table, rec in _copy_of_scene(tables, copy, copy % seeds, pads):
                writers[table].write(rec)
    finally:
        for w in writers.values():
            w.close()
    rows = {t: w.rows for t, w in writers.items()}
    rows.update({t: len(tables[t]) for t in _SHARED})
    size = sum(p.stat().st_size for p in (out / version).glob("*.json"))
    return InflateResult(out, rows, size)


def _copy_of_scene(
    tables: dict[str, list[dict]], copy: int, which: int, pads: dict[str, int]
) -> Iterator[tuple[str, dict[str, Any]]]:
    """The rows of copy ``copy`` of seed scene ``which``, fresh tokens, padding included."""
    scene = tables["scene"][which]
    samples = {r["token"]: r for r in tables["sample"] if r["scene_token"] == scene["token"]}
    data = [r for r in tables["sample_data"] if r["sample_token"] in samples]
    poses = {r["ego_pose_token"] for r in data}
    anns = [r for r in tables["sample_annotation"] if r["sample_token"] in samples]
    insts = {r["instance_token"] for r in anns}
    mine = {scene["token"], *samples, *(r["token"] for r in data), *poses}
    mine |= {r["token"] for r in anns} | insts
    tokens = {t: _fresh(t, copy) for t in mine}
    yield (
        "scene",
        {
            **_remap(scene, tokens),
            "name": f"scene-c{copy:04d}",
            "description": f"copy {copy} of {scene['name']}",
        },
    )
    for rec in samples.values():
        yield "sample", _remap(rec, tokens)
    pose_of = {r["token"]: r for r in tables["ego_pose"] if r["token"] in poses}
    for rec in data:
        yield "sample_data", _remap(rec, tokens)
    for token in sorted(poses):
        yield "ego_pose", _remap(pose_of[token], tokens)
    for rec in anns:
        yield "sample_annotation", _remap(rec, tokens)
    for rec in tables["instance"]:
        if rec["token"] in insts:
            yield "instance", _remap(rec, tokens)
    # Padding: sweeps of other sensors (non-key frames with their own poses), more boxes,
    # more instances; unlinked (prev / next empty), as the devkit accepts.
    # Copies of camera rows only: a LiDAR copy would join the scene's ego track.
    cams = [r for r in data if r["fileformat"] != "pcd"] or data
    for k in range(pads["sample_data"]):
        base = cams[k % len(cams)]
        token = _fresh(base["token"], copy, f"pad{k}")
        yield "ego_pose", {**pose_of[base["ego_pose_token"]], "token": token}
        yield (
            "sample_data",
            {
                **_remap(base, tokens),
                "token": token,
                "ego_pose_token": token,
                "is_key_frame": False,
                "prev": "",
                "next": "",
            },
        )
    for k in range(pads["sample_annotation"] if anns else 0):
        base = anns[k % len(anns)]
        yield (
            "sample_annotation",
            {
                **_remap(base, tokens),
                "token": _fresh(base["token"], copy, f"pad{k}"),
                "prev": "",
                "next": "",
            },
        )
    inst = [r for r in tables["instance"] if r["token"] in insts]
    for k in range(pads["instance"] if inst else 0):
        base = inst[k % len(inst)]
        yield "instance", {**_remap(base, tokens), "token": _fresh(base["token"], copy, f"pad{k}")}
