"""The nuScenes table index: chunked JSON reading, the cache, its invalidation and sharing."""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import shutil
from pathlib import Path

import msgspec
import numpy as np
import pytest

from nova_data.errors import SourceError
from nova_data.sources.nuscenes.json_chunks import iter_json_chunks
from nova_data.sources.nuscenes.source import NuScenesSource
from nova_data.sources.nuscenes.table_index import TableIndex
from nova_data.storage import cache_dir

VERSION = "v1.0-mini"


def _records(path: Path, chunk_bytes: int) -> list:
    data = path.read_bytes()
    out = []
    for chunk in iter_json_chunks(path, None, chunk_bytes):
        for offset, length in zip(chunk.offsets, chunk.lengths):
            out.append(json.loads(data[offset : offset + length]))
    return out


@pytest.mark.parametrize("indent", [None, 0, 2])
@pytest.mark.parametrize("chunk_bytes", [40, 777, 1 << 20])
def test_chunks_give_every_record_and_its_byte_span(tmp_path, indent, chunk_bytes):
    # Braces and brackets inside strings, nested objects, multi-byte UTF-8, escapes.
    rows = [
        {
            "token": f"{i:032x}",
            "name": "é}]" * (i % 3) + '\\"{',
            "nested": {"a": [1, {"b": "}"}]} if i % 5 == 0 else [],
            "sample_token": str(i % 7),
        }
        for i in range(500)
    ]
    path = tmp_path / "t.json"
    path.write_text(json.dumps(rows, indent=indent, ensure_ascii=False))
    assert _records(path, chunk_bytes) == rows


def test_chunks_decode_columns_and_accept_what_pythons_json_accepts(tmp_path):
    path = tmp_path / "t.json"
    # NaN: invalid JSON, but Python's json (the devkit's reader) takes it.
    path.write_text('[{"token": "a", "v": NaN}, {"token": "b", "v": 1.5}]')
    row = msgspec.defstruct("Row", [("token", str)])
    chunks = iter_json_chunks(path, msgspec.json.Decoder(list[row]))
    assert [r.token for chunk in chunks for r in chunk.rows] == ["a", "b"]
    assert _records(path, 1 << 20)[1] == {"token": "b", "v": 1.5}


@pytest.mark.parametrize(
    "text, where",
    [
        ('[{"token": "a"}, {"token": "b"', "truncated"),
        ('[{"token": "a"},, {"token": "b"}]', "byte 16"),
        ('[{"token": "a"},]', "byte 16"),
        ('[{"token": "a"} {"token": "b"}]', "byte 16"),
        ('[{"token": "a"}, {"token": "b" x}]', "byte 31"),
        ('{"token": "a"}', "array"),
        ('[{"token": "a"}] trailing', "after the array"),
        ('[{"token": "a"}, 5]', "byte 17"),
    ],
)
def test_broken_json_names_the_file_and_byte(tmp_path, text, where):
    path = tmp_path / "broken.json"
    path.write_text(text)
    decoder = msgspec.json.Decoder(list[msgspec.defstruct("R", [("token", str)])])
    with pytest.raises(SourceError, match=rf"broken\.json.*{where}"):
        list(iter_json_chunks(path, decoder, 8))


def _index_dirs(cache: Path) -> list[Path]:
    root = cache / "nuscenes-index"
    return sorted(p for p in root.iterdir()) if root.is_dir() else []


@pytest.fixture
def dataroot(nuscenes_root, tmp_path) -> Path:
    """A private copy of the one-scene export (its tables may be changed)."""
    root = tmp_path / "root"
    shutil.copytree(nuscenes_root, root, symlinks=True)
    return root


def test_cache_miss_then_hit_and_a_changed_table_invalidates(dataroot, tmp_path, monkeypatch):
    import nova_data.sources.nuscenes.table_index as ti

    cache = tmp_path / "cache"
    first = NuScenesSource(dataroot, VERSION, index_cache=cache).load("scene-0061")
    (index,) = _index_dirs(cache)
    meta = json.loads((index / "index.json").read_text())
    assert meta["summary"]["sample_data"]["rows"] > 0 and meta["codec"]["kind"] == "hex"

    def no_build(*args, **kwargs):
        raise AssertionError("the index was rebuilt on a cache hit")

    monkeypatch.setattr(ti, "_build", no_build)
    again = NuScenesSource(dataroot, VERSION, index_cache=cache).load("scene-0061")
    assert [f.token for f in again.frames] == [f.token for f in first.frames]
    monkeypatch.undo()

    # A changed table: a new key, the old index of this folder removed.
    path = dataroot / VERSION / "sample_annotation.json"
    path.write_text(path.read_text() + "\n")
    NuScenesSource(dataroot, VERSION, index_cache=cache)
    (rebuilt,) = _index_dirs(cache)
    assert rebuilt.name != index.name


def test_same_size_change_in_the_middle_is_caught_on_read(dataroot, tmp_path, monkeypatch):
    """The quick fingerprint misses a same-size, same-mtime edit in the middle of a
    table; reading a record whose bytes moved then fails with a clear error, never with
    another record's content."""

    monkeypatch.setattr(cache_dir, "_EDGE", 64)  # the table is small: its ends must not cover it
    cache = tmp_path / "cache"
    NuScenesSource(dataroot, VERSION, index_cache=cache)
    path = dataroot / VERSION / "sample_data.json"
    rows = json.loads(path.read_text())
    stat = path.stat()
    # Swap two records of the same length: sizes, ends and mtime unchanged.
    lengths = {}
    for i, r in enumerate(rows[1:-1], 1):
        lengths.setdefault(len(json.dumps(r, indent=0, separators=(",", ":"))), []).append(i)
    i, j = next(v for v in lengths.values() if len(v) > 1)[:2]
    rows[i], rows[j] = rows[j], rows[i]
    text = "[\n" + ",\n".join(json.dumps(r, indent=0, separators=(",", ":")) for r in rows) + "\n]"
    if len(text.encode()) != stat.st_size:
        pytest.skip("the export's formatting differs from the one rewritten here")
    path.write_text(text)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    source = NuScenesSource(dataroot, VERSION, index_cache=cache)
    with pytest.raises(SourceError, match="changed after it was indexed"):
        for name in source.scene_names():
            source.load(name)
    # The full fingerprint sees the change and indexes anew.
    full = NuScenesSource(dataroot, VERSION, index_cache=cache, index_fingerprint="full")
    assert full.load("scene-0061").frames


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete", "garbage_meta"])
def test_corrupt_cache_is_rebuilt_with_a_warning(dataroot, tmp_path, caplog, damage):
    cache = tmp_path / "cache"
    want = NuScenesSource(dataroot, VERSION, index_cache=cache).load("scene-0061")
    (index,) = _index_dirs(cache)
    target = index / "sample_data.offset.npy"
    if damage == "truncate":
        target.write_bytes(target.read_bytes()[:-9])
    elif damage == "flip":
        data = bytearray(target.read_bytes())
        data[-3] ^= 0x40
        target.write_bytes(bytes(data))
    elif damage == "delete":
        target.unlink()
    else:
        (index / "index.json").write_text("{not json")
    with caplog.at_level(logging.WARNING):
        got = NuScenesSource(dataroot, VERSION, index_cache=cache).load("scene-0061")
    assert "rebuilding the table index" in caplog.text
    assert [a.track_id for f in got.frames for a in f.agents] == [
        a.track_id for f in want.frames for a in f.agents
    ]
    assert np.array_equal(got.ego_track.timestamps_us, want.ego_track.timestamps_us)
    (rebuilt,) = _index_dirs(cache)
    TableIndex._load(rebuilt, json.loads((rebuilt / "index.json").read_text())["tables"])


def _open_index(args):
    root, cache = args
    source = NuScenesSource(Path(root), VERSION, index_cache=Path(cache))
    return [f.token for f in source.load("scene-0061").frames]


def test_two_processes_build_one_cache_at_once(dataroot, tmp_path):
    cache = tmp_path / "cache"
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        a, b = pool.map(_open_index, [(str(dataroot), str(cache))] * 2)
    assert a == b and a
    assert [p.name for p in _index_dirs(cache) if p.name.startswith(".")] == []
    assert len(_index_dirs(cache)) == 1


def test_read_only_cache_with_an_index_is_used(dataroot, tmp_path):
    cache = tmp_path / "cache"
    NuScenesSource(dataroot, VERSION, index_cache=cache)
    for path in [cache, *cache.rglob("*")]:
        path.chmod(0o555 if path.is_dir() else 0o444)
    try:
        assert NuScenesSource(dataroot, VERSION, index_cache=cache).load("scene-0061").frames
    finally:
        for path in [cache, *cache.rglob("*")]:
            path.chmod(0o755 if path.is_dir() else 0o644)


def test_tokens_that_are_not_hex_use_the_text_codec(dataroot, tmp_path):
    """Tokens of another form (a third-party export) index as their UTF-8 bytes."""
    folder = dataroot / VERSION
    tables = {p.stem: p.read_text() for p in folder.glob("*.json")}
    tokens = set()
    for text in tables.values():
        for rec in json.loads(text):
            tokens.add(rec["token"])
    # Rename every token of the dataset to a longer, non-hex one in all tables.
    for name, text in tables.items():
        for token in tokens:
            text = text.replace(f'"{token}"', f'"tok-{token}"')
        (folder / f"{name}.json").write_text(text)
    cache = tmp_path / "cache"
    scene = NuScenesSource(dataroot, VERSION, index_cache=cache).load("scene-0061")
    assert scene.frames[0].token.startswith("tok-")
    (index,) = _index_dirs(cache)
    assert json.loads((index / "index.json").read_text())["codec"]["kind"] == "text"


def test_positioned_reads_give_what_the_in_memory_index_gives(dataroot, tmp_path, monkeypatch):
    """Large index files are read by pread, small ones whole: both give the same scene."""
    import nova_data.sources.nuscenes.table_index as ti

    want = NuScenesSource(dataroot, VERSION, index_cache=tmp_path / "a").load("scene-0061")
    monkeypatch.setattr(ti, "_held_whole", lambda name: name.endswith(".fence.npy"))
    monkeypatch.setattr(ti, "FENCE", 4)  # many blocks
    source = NuScenesSource(dataroot, VERSION, index_cache=tmp_path / "b")
    columns = source.tables.index._a
    assert all(isinstance(v, ti._NpyFile) for k, v in columns.items() if "fence" not in k)
    got = source.load("scene-0061")
    assert [f.token for f in got.frames] == [f.token for f in want.frames]
    assert [a.track_id for f in got.frames for a in f.agents] == [
        a.track_id for f in want.frames for a in f.agents
    ]
    assert np.array_equal(got.ego_track.timestamps_us, want.ego_track.timestamps_us)
    assert source.tables.index.find("sample_data", "0" * 32) is None
    assert source.tables.index.find("sample_data", "not a token") is None


def _shard_bytes(out: Path) -> list[bytes]:
    manifest = json.loads((out / "manifest.json").read_text())
    return [(out / s["path"]).read_bytes() for s in manifest["shards"]]


def test_shards_are_the_same_from_a_cold_or_warm_cache_and_from_grown_tables(
    nuscenes_root3, small_record_config, tmp_path
):
    """One scene built three ways: tables of 3 scenes with an empty index cache, the same
    with the cache filled, and tables grown to 2 % of trainval (14 copied scenes)."""
    from nova_data.build import BuildConfig, build_shards
    from nova_data.town.export.inflate_tables import inflate_tables

    big = inflate_tables(nuscenes_root3, tmp_path / "big", 0.02)
    assert big.rows["scene"] == 17 and big.rows["sample_data"] > 50_000
    outs = []
    for k, (root, cache) in enumerate(
        [(nuscenes_root3, "c1"), (nuscenes_root3, "c1"), (big.root, "c2")]
    ):
        out = tmp_path / f"out{k}"
        result = build_shards(
            BuildConfig(
                out=out,
                source="nuscenes",
                root=root,
                scenes=("scene-0103",),
                record=small_record_config,
                index_cache=tmp_path / cache,
            )
        )
        assert not result.errors and result.records > 0
        outs.append(_shard_bytes(out))
    assert outs[0] == outs[1] == outs[2]


def test_a_worker_trusts_the_drivers_check_only_for_the_same_files(dataroot, tmp_path, monkeypatch):
    """The driver checks the index's files (CRC-32C); a worker given its stamps checks
    none of the files that still have them, and checks again one that is another file."""
    import types

    import google_crc32c

    cache = tmp_path / "cache"
    driver = NuScenesSource(dataroot, VERSION, index_cache=cache)
    stamps = driver.index_stamps
    checked: list[int] = []
    whole, streamed = google_crc32c.value, cache_dir.crc32c_file

    def hashed(**options) -> int:
        """How many of the index's files opening the source checks."""
        checked.clear()
        with monkeypatch.context() as m:
            crc = types.SimpleNamespace(
                value=lambda data: checked.append(1) or whole(data), extend=google_crc32c.extend
            )
            m.setattr(cache_dir, "google_crc32c", crc)
            m.setattr(cache_dir, "crc32c_file", lambda path: checked.append(1) or streamed(path))
            NuScenesSource(dataroot, VERSION, index_cache=cache, **options)
        return len(checked)

    alone, trusted = hashed(), hashed(index_verified=stamps)
    assert (alone, trusted) == (len(stamps), 0)
    worker = NuScenesSource(dataroot, VERSION, index_cache=cache, index_verified=stamps)
    assert worker.index_stamps == stamps
    assert [f.token for f in worker.load("scene-0061").frames] == [
        f.token for f in driver.load("scene-0061").frames
    ]
    # The same bytes written again are another file (a new inode): checked again.
    (index,) = _index_dirs(cache)
    target = index / "sample_data.offset.npy"
    data = target.read_bytes()
    target.unlink()
    target.write_bytes(data)
    assert cache_dir.file_stamp(target) != stamps["sample_data.offset.npy"]
    assert hashed(index_verified=stamps) == 1


def test_find_whole_gives_what_find_gives(dataroot, tmp_path):
    source = NuScenesSource(dataroot, VERSION, index_cache=tmp_path / "cache")
    index = source.tables.index
    tokens = list(source.tables.small["calibrated_sensor"])
    rows = index.find_whole("calibrated_sensor", [*tokens, "0" * 32, "not a token", ""])
    assert list(rows[: len(tokens)]) == [index.find("calibrated_sensor", t) for t in tokens]
    assert list(rows[len(tokens) :]) == [-1, -1, -1]
