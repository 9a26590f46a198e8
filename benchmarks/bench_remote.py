"""Reading shards from an S3 endpoint against the local disk, in one run.

Run: ``make bench-remote`` (``python benchmarks/bench_remote.py [--scenes 12]``; needs
``moto[server]``, in the dev extra). Builds town scenes in the nuScenes layout (20 s
scenes, 2 Hz key frames, the default record config), uploads the dataset to a bucket of a
local S3-compatible server (moto's standalone server, in its own process on 127.0.0.1,
as an endpoint is; shards of 1 MB, so an epoch streams through several), then streams one
epoch of model-ready samples (``ShardIterableDataset``, to_tensors, one process) from:
the local folder; the bucket with an empty shard cache (cold: every shard downloaded and
checked); the bucket with the cache filled (warm); the bucket without a cache (row
groups by range requests). Prints samples/s (median of 3) and the bytes/s of: a plain
sequential download of the shards from the endpoint, the shard cache's own download of
them (sha256, write, fsync; no decoding), and the cold epoch (the dataset opened,
downloads and decoding), with the best a cold epoch can do: the slower of the download
and a warm epoch.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pyarrow.fs as pafs
from town_data import town_shards

from nova_data import ShardIterableDataset
from nova_data.engine import limit_threads
from nova_data.reading.shard_cache import ShardCache
from nova_data.storage.store import Store


def _epoch(root, cache=None, verify=True) -> float:
    ds = ShardIterableDataset(root, cache_dir=cache, verify=verify)
    t = time.perf_counter()
    n = sum(1 for _ in ds)
    return n / (time.perf_counter() - t)


def _start_server() -> tuple[subprocess.Popen, str]:
    """moto's S3 server in a child process on a free loopback port, once it answers."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while True:
        try:
            urllib.request.urlopen(url, timeout=1).close()
            return proc, url
        except OSError:
            if proc.poll() is not None or time.time() > deadline:
                proc.kill()
                sys.exit("the moto server did not start")
            time.sleep(0.1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=12)
    parser.add_argument("--tmp", type=Path, default=None)
    args = parser.parse_args()
    limit_threads()
    tmp = args.tmp or Path(tempfile.mkdtemp(prefix="nova-bench-remote-"))
    # 1 MB shards: several to stream through.
    local = town_shards(tmp, args.scenes, "shards-1mb", max_shard_mb=1.0)
    manifest = json.loads((local / "manifest.json").read_text())
    total = sum(s["bytes"] for s in manifest["shards"])
    server, url = _start_server()
    os.environ.update(AWS_ACCESS_KEY_ID="bench", AWS_SECRET_ACCESS_KEY="bench")
    query = f"endpoint_override={url}&scheme=http&region=us-east-1"
    uri = f"s3://bench/ds?{query}&allow_bucket_creation=true"
    fs, base = pafs.FileSystem.from_uri(uri)
    fs.create_dir("bench")
    pafs.copy_files(str(local), base, destination_filesystem=fs)
    try:
        rates: dict[str, list[float]] = {
            "local": [],
            "local_trusted": [],
            "cold": [],
            "warm": [],
            "range": [],
        }
        download, fetch, warm_s = [], [], []
        store = Store(uri)
        for k in range(3):
            rates["local"].append(_epoch(local))
            rates["local_trusted"].append(_epoch(local, verify=False))
            cache = tmp / f"cache-{k}"
            t = time.perf_counter()
            rates["cold"].append(_epoch(uri, cache))
            cold_s = time.perf_counter() - t
            t = time.perf_counter()
            rates["warm"].append(_epoch(uri, cache))
            warm_s.append(time.perf_counter() - t)
            rates["range"].append(_epoch(uri))
            t = time.perf_counter()
            for s in manifest["shards"]:
                with fs.open_input_stream(f"{base}/{s['path']}") as fh:
                    while fh.read(1 << 20):
                        pass
            download.append((total / (time.perf_counter() - t), total / cold_s))
            shutil.rmtree(cache)
            only = ShardCache(tmp / f"fetch-{k}")
            t = time.perf_counter()
            for s in manifest["shards"]:
                only.fetch(store, s["path"], s["sha256"], s["bytes"])
            fetch.append(total / (time.perf_counter() - t))
            shutil.rmtree(only.folder)
    finally:
        server.terminate()
        server.wait(timeout=30)
    n = sum(s["rows"] for s in manifest["shards"])
    med = {k: statistics.median(v) for k, v in rates.items()}
    plain = statistics.median(d[0] for d in download)
    cold_bps = statistics.median(d[1] for d in download)
    print(f"{n} records in {len(manifest['shards'])} shards, {total / 1e6:.1f} MB; one process")
    print("\n| read from | samples/s (median of 3) | vs local |")
    print("| --- | ---: | ---: |")
    labels = {
        "local": "local folder (each shard's sha256 checked once per process)",
        "local_trusted": "local folder, verify=False",
        "cold": "S3 endpoint, empty cache (download + sha256 + read)",
        "warm": "S3 endpoint, cache filled",
        "range": "S3 endpoint, no cache (range requests)",
    }
    for key, label in labels.items():
        print(f"| {label} | {med[key]:.0f} | {med[key] / med['local']:.2f}x |")
    fetched = statistics.median(fetch)
    warm_bps = total / statistics.median(warm_s)
    best = min(plain, warm_bps)
    print(
        f"\nbytes/s, the dataset opened included: plain sequential download {plain / 1e6:.0f} "
        f"MB/s; the shard cache's download (sha256, write, fsync) {fetched / 1e6:.0f} MB/s "
        f"({fetched / plain:.2f}x); a warm epoch {warm_bps / 1e6:.0f} MB/s; the cold epoch "
        f"{cold_bps / 1e6:.0f} MB/s ({cold_bps / best:.2f}x the slower of download and warm "
        "epoch, the best a cold epoch can do)"
    )


if __name__ == "__main__":
    sys.exit(main())
