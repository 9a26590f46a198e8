"""Dataset roots on local disk and on other filesystems: whole files or nothing."""

from __future__ import annotations

import hashlib
import json

import pytest

from nova_data.build import BuildConfig, build_shards
from nova_data.errors import ConfigError
from nova_data.reading.check import validate_dataset
from nova_data.storage.store import Store


@pytest.mark.parametrize("kind", ["local", "file-uri", "memory"])
def test_a_failed_write_publishes_nothing(kind, tmp_path):
    if kind == "memory":
        pytest.importorskip("fsspec")
    target = {
        "local": str(tmp_path / "root"),
        "file-uri": f"file://{tmp_path}/root",
        "memory": f"memory://nova-store-{tmp_path.name}/root",
    }[kind]
    store = Store(target)
    store.write_text("a/b.json", '{"ok": 1}')
    assert store.exists("a/b.json") and store.read_text("a/b.json") == '{"ok": 1}'
    assert store.size("a/b.json") == 9 and store.size("a/missing") == -1
    with pytest.raises(RuntimeError), store.writing("a/c.bin") as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("writer died")
    assert not store.exists("a/c.bin")
    assert store.files("a") == ["a/b.json"] and store.dirs() == ["a"]
    assert store.sha256("a/b.json") == hashlib.sha256(b'{"ok": 1}').hexdigest()
    if store.local is not None:
        assert list((tmp_path / "root" / "a").iterdir()) == [tmp_path / "root" / "a" / "b.json"]


def test_an_unknown_uri_scheme_is_a_clear_error():
    with pytest.raises(ConfigError, match="nosuchfs"):
        Store("nosuchfs://bucket/x")


def test_a_build_to_a_filesystem_uri_equals_the_local_build(
    nuscenes_root3, small_record_config, tmp_path
):
    pytest.importorskip("fsspec")

    def config(out):
        return BuildConfig(
            out=out,
            source="nuscenes",
            root=nuscenes_root3,
            workers=1,
            scenes=("scene-0061", "scene-0103"),
            format="both",
            record=small_record_config,
        )

    build_shards(config(tmp_path / "local"))
    uri = f"memory://nova-build-{tmp_path.name}/ds"
    result = build_shards(config(uri))
    assert result.records == 14 and not result.errors
    store = Store(uri)
    manifest = (tmp_path / "local" / "manifest.json").read_text()
    assert store.read_text("manifest.json") == manifest
    for shard in json.loads(manifest)["shards"]:
        assert store.read_bytes(shard["path"]) == (tmp_path / "local" / shard["path"]).read_bytes()
    assert validate_dataset(uri) == []
    store.delete(json.loads(manifest)["shards"][0]["path"])
    assert any("missing" in p for p in validate_dataset(uri))
    again = build_shards(config(uri))  # resumes from the markers kept in the store
    assert again.skipped_done == 2 and store.read_text("manifest.json") == manifest
    assert validate_dataset(uri) == []  # the deleted shard was packed again
