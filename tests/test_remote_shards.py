"""Shards in an S3 bucket, served by a real S3-compatible server on the loopback (moto's
standalone server): build into it, read from it (cached or by range), train from it."""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest
from torch.utils.data import DataLoader

from nova_data import ShardDataset, ShardIterableDataset
from nova_data.build import BuildConfig, build_shards
from nova_data.errors import ShardError

moto_server = pytest.importorskip("moto.server")


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    """(URI prefix of a fresh bucket, endpoint): the server stops when the module ends."""
    server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    saved = {k: os.environ.get(k) for k in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY")}
    os.environ.update(AWS_ACCESS_KEY_ID="testing", AWS_SECRET_ACCESS_KEY="testing")
    endpoint = f"http://{host}:{port}"
    query = f"endpoint_override={endpoint}&scheme=http&region=us-east-1&allow_bucket_creation=true"
    try:
        yield (lambda key: f"s3://nova-test/{key}?{query}"), endpoint
    finally:
        server.stop()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _build(root, out, record_config):
    cfg = BuildConfig(
        out=out, source="nuscenes", root=root, record=record_config, split_by="log-hash",
        val_fraction=0.0, row_group_size=3, max_shard_mb=0.05,
    )  # fmt: skip
    result = build_shards(cfg)
    assert not result.errors and not result.failed


@pytest.fixture(scope="module")
def buckets(s3, nuscenes_root3, small_record_config, tmp_path_factory):
    """The same build in the bucket and on the local disk (several small shards)."""
    uri, _ = s3
    local = tmp_path_factory.mktemp("local") / "ds"
    _build(nuscenes_root3, local, small_record_config)
    _build(nuscenes_root3, uri("ds"), small_record_config)
    return uri("ds"), local


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def test_remote_records_equal_the_local_ones_cached_or_by_range(buckets, tmp_path):
    uri, local = buckets
    want = ShardDataset(local, transform=None)
    manifest = json.loads((local / "manifest.json").read_text())
    assert len(manifest["shards"]) >= 3
    cached = ShardDataset(uri, transform=None, cache_dir=tmp_path / "cache")
    ranged = ShardDataset(uri, transform=None)  # no cache: row groups by range requests
    assert len(cached) == len(ranged) == len(want) == 21
    for i in (0, 7, 20, 3):
        for got in (cached[i], ranged[i]):
            assert got.keys() == want[i].keys()
            assert all(_same(got[k], want[i][k]) for k in got), i
    # The cache holds each shard once, by its sha256, with the manifest's bytes.
    files = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert set(files) <= {f"{s['sha256']}.parquet" for s in manifest["shards"]}
    assert not list((tmp_path / "cache").glob(".*.partial"))


def test_the_cache_stays_under_its_limit_and_refetches_what_it_evicted(buckets, tmp_path):
    uri, local = buckets
    shards = json.loads((local / "manifest.json").read_text())["shards"]
    limit = max(s["bytes"] for s in shards) + 1  # room for one shard
    ds = ShardDataset(uri, transform=None, cache_dir=tmp_path / "c", cache_limit_bytes=limit)
    ids = [ds[i]["record_id"] for i in range(len(ds))]
    assert len(set(ids)) == 21
    held = [p for p in (tmp_path / "c").iterdir() if not p.name.startswith(".")]
    assert len(held) == 1 and sum(p.stat().st_size for p in held) <= limit
    again = ShardDataset(uri, transform=None, cache_dir=tmp_path / "c", cache_limit_bytes=limit)
    assert again[0]["record_id"] == ids[0]  # evicted earlier: fetched again, checked


def test_a_replaced_remote_shard_is_refused_by_its_sha256(s3, buckets, tmp_path):
    import pyarrow.fs as pafs

    uri, local = buckets
    copy_uri = uri.replace("/ds?", "/tampered?")
    fs, base = pafs.FileSystem.from_uri(copy_uri)
    pafs.copy_files(str(local), base, destination_filesystem=fs)
    shard = json.loads((local / "manifest.json").read_text())["shards"][0]
    data = bytearray((local / shard["path"]).read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size, other bytes
    with fs.open_output_stream(f"{base}/{shard['path']}") as fh:
        fh.write(bytes(data))
    ds = ShardDataset(copy_uri, transform=None, cache_dir=tmp_path / "c")
    with pytest.raises(ShardError, match="do not match the manifest's sha256"):
        ds[0]
    assert not [p for p in (tmp_path / "c").iterdir()]  # nothing unverified kept


def test_an_object_replaced_after_opening_is_refused_by_range_reads(s3, buckets, tmp_path):
    """Read by range requests (no cache), a shard replaced after the dataset opened it by
    another valid shard of the same size (its pages pass their own CRCs) is refused, not
    read as this shard's records."""
    import pyarrow.fs as pafs

    uri, local = buckets
    copy_uri = uri.replace("/ds?", "/swapped?")
    fs, base = pafs.FileSystem.from_uri(copy_uri)
    pafs.copy_files(str(local), base, destination_filesystem=fs)
    ds = ShardDataset(copy_uri, transform=None, columns=["record_id"])
    first = ds[0]["record_id"]  # opens shard 0
    shard = json.loads((local / "manifest.json").read_text())["shards"][0]
    data = (local / shard["path"]).read_bytes()
    time.sleep(1.1)  # a later modification time, as an upload's
    with fs.open_output_stream(f"{base}/{shard['path']}") as fh:
        fh.write(data)  # the same bytes, another object
    ds.shards._cache.clear()  # no row group held: the next read goes to the object
    with pytest.raises(ShardError, match="replaced since the dataset opened it"):
        ds[0]
    assert first


def test_workers_share_one_cache_and_see_every_record_once(buckets, tmp_path):
    uri, _ = buckets
    ds = ShardIterableDataset(uri, columns=["record_id"], batch_size=2, transform=None,
                              cache_dir=tmp_path / "shared")  # fmt: skip
    loader = DataLoader(ds, batch_size=2, num_workers=2, collate_fn=list,
                        multiprocessing_context="spawn")  # fmt: skip
    seen = [r["record_id"] for batch in loader for r in batch]
    assert len(seen) == len(set(seen)) == 21


def test_train_reads_its_shards_from_the_bucket(buckets, tmp_path, monkeypatch):
    from nova_data.drive.model.train import TrainConfig, train

    uri, _ = buckets
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    out = tmp_path / "run"
    train(TrainConfig.of(data=uri, out=out, steps=3, batch_size=4, device="cpu"))
    config = json.loads((out / "config.json").read_text())
    assert config["train"]["data"] == uri
    assert (out / "checkpoint.pt").is_file()
    assert any((tmp_path / "xdg" / "nova-data" / "shards").glob("*.parquet"))


def test_a_file_uri_reads_like_the_folder(buckets):
    _, local = buckets
    a = ShardDataset(f"file://{local}", transform=None)
    b = ShardDataset(local, transform=None)
    assert [a[i]["record_id"] for i in range(len(a))] == [b[i]["record_id"] for i in range(len(b))]


def test_train_data_option_takes_uris_and_checks_folders(tmp_path):
    import click
    from nova_data_cli.params import DatasetLocation

    kind = DatasetLocation()
    assert kind.convert("s3://bucket/ds?scheme=http", None, None) == "s3://bucket/ds?scheme=http"
    assert kind.convert(f"file://{tmp_path}", None, None) == tmp_path
    with pytest.raises(click.BadParameter, match="does not exist"):
        kind.convert(str(tmp_path / "missing"), None, None)


def test_the_stream_queues_the_shards_it_will_enter_in_order_of_first_use(buckets, tmp_path):
    uri, _ = buckets
    cache = tmp_path / "c"
    ds = ShardIterableDataset(uri, columns=["record_id"], transform=None, cache_dir=cache, seed=3)
    shards = len(ds.shards.shards)
    assert shards >= 3
    first_use = list(dict.fromkeys(k for k, _, _ in ds.epoch_order()))
    stream = iter(ds)
    first = next(stream)
    # The shard being read is fetched in the reader; every later one is queued, in the
    # order the shuffled stream first needs them (dicts keep insertion order).
    assert list(ds.shards._fetches) == first_use[1:]
    for future in ds.shards._fetches.values():
        future.result(timeout=60)
    assert len(list(cache.glob("*.parquet"))) == shards
    rest = [r["record_id"] for r in stream]
    assert len({first["record_id"], *rest}) == 21
    # With a cache limit only what fills half of it is queued at a time.
    sizes = [s.bytes for s in ds.shards.shards]
    small = ShardIterableDataset(
        uri,
        columns=["record_id"],
        transform=None,
        cache_dir=tmp_path / "small",
        cache_limit_bytes=2 * max(sizes) + 1,
        seed=3,
    )
    stream = iter(small)
    next(stream)
    assert list(small.shards._fetches) == first_use[1:2]
    assert len({r["record_id"] for r in stream}) == 20
