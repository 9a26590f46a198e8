"""WOD-E2E conversion: shard indexing, frames/s and per-worker memory on a real-size segment.

Run: ``make bench-wod-e2e`` (``python benchmarks/bench_wod_e2e.py [SECONDS] [PAD_MB]``,
defaults 20 s and 2.3 MB). Synthesises one town sequence of SECONDS at 10 Hz with the
release's eight cameras at their published sizes (972x1079 ...), then pads every record
with an unknown field to PAD_MB per frame (the release's ~2.3 MB; the town's JPEGs are
smaller than real photographs, and the reader must still read and CRC-check every byte).
Reported, one core: the cold index pass over the shards, the warm one (cached), and
``build-shards --workers 1`` in a fresh process (frames/s end to end, the worker's peak
RSS). Last, the same sequence hidden among 15 copies under other sequence ids, spread
over 16 shards: the build of that one sequence must cost the same memory (flat in the
number of shards and frames around it); its wall time includes hashing all 16 shards,
which its frames come from. Then every sequence of those shards, with and without
``--source-hashes``: each shard is hashed once per worker process, not once per sequence.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from nova_data.formats.protobuf_wire import Message
from nova_data.formats.tfrecord import read_records, write_records
from nova_data.sources.waymo_e2e.index import discover_shards, index_shards
from nova_data.sources.waymo_e2e.protos import decode_frame
from nova_data.town.config import TownConfig
from nova_data.town.export.wod_e2e_export import E2ETraps, export_wod_e2e

PAD_FIELD = 99  # not an E2EDFrame field: skipped by every protobuf reader


def _padded(records: list[bytes], pad_bytes: int) -> list[bytes]:
    out = []
    for data in records:
        extra = max(pad_bytes - len(data), 0)
        out.append(data + Message().bytes(PAD_FIELD, b"\0" * extra).serialize() if extra else data)
    return out


def _renamed(data: bytes, old: str, new: str) -> bytes:
    """The record with its sequence id replaced (same length: 32 hex digits)."""
    return data.replace(old.encode(), new.encode(), 1)


def _build(
    root: Path, out: Path, cache: Path, name: str | None, *extra: str
) -> tuple[float, float, int]:
    """(wall s, peak worker RSS MB, records) of a fresh build-shards process converting
    sequence ``name`` (None: every sequence; the RSS and records are then the first's)."""
    cli = [sys.executable, "-m", "nova_data_cli.main", "build-shards", "--source", "waymo-e2e"]
    scenes = [] if name is None else ["--scenes", name]
    t = time.perf_counter()
    subprocess.run(
        [
            *cli,
            "--root",
            str(root),
            "--out",
            str(out),
            "--workers",
            "1",
            *scenes,
            "--index-cache",
            str(cache),
            *extra,
        ],
        check=True,
        capture_output=True,
    )
    wall = time.perf_counter() - t
    if name is None:
        name = sorted(p.stem for p in (out / ".state").glob("*.json"))[0]
    marker = json.loads((out / ".state" / f"{name}.json").read_text())
    return wall, marker["peak_rss_mb"], marker["episode"]["records"]


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
    pad_mb = float(sys.argv[2]) if len(sys.argv) > 2 else 2.3
    tmp = Path(tempfile.mkdtemp(prefix="nova-bench-e2e-"))
    t = time.perf_counter()
    raw = export_wod_e2e(
        tmp / "raw",
        TownConfig(scene_duration_s=seconds),
        0,
        1,
        shards=1,
        image_scale=1.0,
        traps=E2ETraps(differing_lengths=False),
    )
    synth_s = time.perf_counter() - t
    (shard,) = discover_shards(raw)
    records = _padded(list(read_records(shard)), round(pad_mb * 1e6))
    name = decode_frame(records[0], "bench").sequence
    root = tmp / "one"
    root.mkdir()
    write_records(root / shard.name, records)
    (root / "val_sequence_name_to_scenario_cluster.json").write_bytes(
        (raw / "val_sequence_name_to_scenario_cluster.json").read_bytes()
    )
    size_mb = (root / shard.name).stat().st_size / 1e6
    n = len(records)
    t = time.perf_counter()
    index_shards(root, tmp / "cache-cold")
    cold = time.perf_counter() - t
    t = time.perf_counter()
    index_shards(root, tmp / "cache-cold")
    warm = time.perf_counter() - t
    wall, peak, built = _build(root, tmp / "out-one", tmp / "cache-one", name)
    many = tmp / "many"
    many.mkdir()
    copies = [records] + [[_renamed(d, name, f"{k:032x}") for d in records] for k in range(1, 16)]
    flat = [d for group in copies for d in group]
    for k in range(16):
        write_records(many / f"val_202504211843.tfrecord-{k:05d}-of-00016", flat[k::16])
    wall_many, peak_many, _ = _build(
        many, tmp / "out-many", tmp / "cache-many", name, "--source-hashes"
    )
    # Every sequence of the 16 shards, each spread over all of them: what recording the
    # shards' sha256 (--source-hashes) costs a whole build.
    wall_all, _, _ = _build(many, tmp / "out-all", tmp / "cache-many", None, "--source-hashes")
    wall_bare, _, _ = _build(many, tmp / "out-bare", tmp / "cache-many", None, "--no-source-hashes")
    print(f"| WOD-E2E conversion (1 worker; town sequence, {seconds:g} s) | value |")
    print("| --- | ---: |")
    print(f"| frames, bytes per frame | {n}, {size_mb / n:.2f} MB |")
    print(f"| synthesis of the sequence (8 cameras, full size), s | {synth_s:.1f} |")
    print(f"| index pass, cold, s ({size_mb:,.0f} MB of shards) | {cold:.3f} |")
    print(f"| index pass, warm (cached), s | {warm:.3f} |")
    print(f"| build-shards end to end, frames/s (process start included) | {built / wall:.1f} |")
    print(f"| build-shards peak worker RSS, MB | {peak:,.0f} |")
    print(
        f"| same sequence among 16 sequences in 16 shards: peak RSS, MB (ratio) | "
        f"{peak_many:,.0f} ({peak_many / peak:.2f}x) |"
    )
    print(f"| same, build wall s (ratio) | {wall_many:.1f} ({wall_many / wall:.2f}x) |")
    print(
        f"| all 16 sequences: build wall s, with / without --source-hashes (ratio) | "
        f"{wall_all:.1f} / {wall_bare:.1f} ({wall_all / wall_bare:.2f}x) |"
    )
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
