"""Seeded fuzzing: flipped and truncated bytes in every kind of input file.

Each trial damages one file of a private copy (a JSON table, a CAN file, the map
expansion, a .pcd.bin, a JPEG, a Waymo component, a shard, the manifest, a done marker)
and runs what reads it. Only nova-data's own errors may escape; a build always leaves a
manifest; a dataset read from damaged shards either raises ShardError or returns records
of verified bytes. Bounded to about a minute (FUZZ_SECONDS).
"""

from __future__ import annotations

import json
import random
import shutil
import time
import zlib
from pathlib import Path

import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.errors import NovaDataError
from nova_data.reading.check import validate_dataset
from nova_data.reading.dataset import ShardDataset
from nova_data.records import iter_scene_records
from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.sources.waymo.source import WaymoSource

pytestmark = pytest.mark.slow  # a minute of fuzzing: `make test-fast` skips it

FUZZ_SECONDS = 60.0
VERSION = "v1.0-mini"


def _mutate(path: Path, rng: random.Random) -> str:
    data = bytearray(path.read_bytes())
    if not data:
        return "empty"
    if rng.random() < 0.3:
        cut = rng.randrange(len(data))
        path.write_bytes(bytes(data[:cut]))
        return f"truncated at {cut}"
    for _ in range(rng.randint(1, 8)):
        data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    path.write_bytes(bytes(data))
    return "flipped"


def _nuscenes_targets(root: Path) -> list[Path]:
    folder = root / VERSION
    rows = json.loads((folder / "sample_data.json").read_text())
    key = [r for r in rows if r["is_key_frame"]]
    pcd = next(r for r in key if r["filename"].endswith(".pcd.bin"))
    jpg = next(r for r in key if r["filename"].endswith(".jpg"))
    return [
        *(folder / f"{t}.json" for t in ("sample_data", "ego_pose", "sample_annotation")),
        *(folder / f"{t}.json" for t in ("sample", "calibrated_sensor", "instance")),
        next((root / "can_bus").glob("*_steeranglefeedback.json")),
        next((root / "can_bus").glob("*_vehicle_monitor.json")),
        next((root / "maps" / "expansion").glob("*.json")),
        root / pcd["filename"],
        root / jpg["filename"],
    ]


def _convert_nuscenes(root: Path, cache: Path, record) -> None:
    source = NuScenesSource(root, VERSION, index_cache=cache)
    for name in source.scene_names():
        for _ in iter_scene_records(source.load(name), record, split="train"):
            pass


def _convert_waymo(root: Path, record) -> None:
    source = WaymoSource(root, allow_empty_map=True)
    for name in source.scene_names():
        for _ in iter_scene_records(source.load(name), record, split="train"):
            pass


def _escapes(fn, *args) -> BaseException | None:
    try:
        fn(*args)
    except NovaDataError:
        return None
    except Exception as exc:  # the failure this test is for
        return exc
    return None


def test_fuzzed_inputs_raise_only_nova_data_errors(
    nuscenes_root, waymo_root, small_record_config, tmp_path
):
    rng = random.Random(20261221)
    deadline = time.monotonic() + FUZZ_SECONDS
    escaped, trials = [], 0
    kinds = ["nuscenes", "waymo"]
    while time.monotonic() < deadline:
        kind = kinds[trials % 2]
        trials += 1
        work = tmp_path / f"t{trials}"
        seed = nuscenes_root if kind == "nuscenes" else waymo_root
        shutil.copytree(seed, work, symlinks=True)
        if kind == "nuscenes":
            target = rng.choice(_nuscenes_targets(work))
        else:
            target = rng.choice(sorted(p for p in work.rglob("*") if p.is_file()))
        how = _mutate(target, rng)
        if kind == "nuscenes":
            exc = _escapes(_convert_nuscenes, work, tmp_path / f"c{trials}", small_record_config)
        else:
            exc = _escapes(_convert_waymo, work, small_record_config)
        if exc is not None:
            escaped.append(f"{target.relative_to(work)} {how}: {type(exc).__name__}: {exc}")
        shutil.rmtree(work)
    assert trials >= 8
    assert not escaped, "\n".join(escaped)


@pytest.mark.parametrize("target", ["shard", "manifest", "marker", "part"])
def test_fuzzed_outputs_are_refused_or_repaired(
    built, nuscenes_root3, small_record_config, tmp_path, target
):
    rng = random.Random(zlib.crc32(target.encode()))  # the same cases in every run
    for trial in range(6):
        ds = tmp_path / f"ds{trial}"
        shutil.copytree(built, ds, symlinks=True)
        manifest = json.loads((ds / "manifest.json").read_text())
        path = {
            "shard": ds / manifest["shards"][0]["path"],
            "manifest": ds / "manifest.json",
            "marker": next((ds / ".state").glob("*.json")),
            "part": next((ds / ".state" / "parts").glob("*.part")),
        }[target]
        _mutate(path, rng)
        assert _escapes(validate_dataset, ds) is None
        if target in ("shard", "manifest"):
            try:
                reader = ShardDataset(ds, transform=None)
                records = [reader[i] for i in range(len(reader))]
            except NovaDataError:
                records = None
            if records is not None:  # then every byte read matched the manifest
                assert target == "manifest" or validate_dataset(ds) == []
        # A rerun of the build repairs whatever it finds damaged.
        exc = _escapes(
            build_shards,
            BuildConfig(out=ds, source="nuscenes", root=nuscenes_root3, record=small_record_config),
        )
        assert exc is None, exc
        assert validate_dataset(ds) == [], target
