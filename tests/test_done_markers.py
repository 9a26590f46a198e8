"""Done markers (nova_data/storage/done_markers.py), the one resume record of build-shards, the
town's exporters and export: read back whole or not at all."""

from __future__ import annotations

import json
import logging

import pytest

from nova_data.storage.done_markers import marker_checksum, read_marker, write_marker
from nova_data.storage.store import Store


def test_a_marker_reads_back_as_written(tmp_path):
    store = Store(tmp_path)
    body = {"scene": "scene-0061", "part": {"bytes": 12, "sha256": "ab"}, "error": None}
    write_marker(store, ".state/scene-0061.json", body)
    assert read_marker(store, ".state/scene-0061.json") == body
    assert read_marker(store, ".state/missing.json") is None  # none: nothing to warn about


def test_key_order_is_kept_when_asked_and_the_checksum_does_not_depend_on_it(tmp_path):
    store = Store(tmp_path)
    body = {"result": [{"z": 1, "a": 2}]}
    write_marker(store, "m.json", body, sort_keys=False)
    raw = json.loads((tmp_path / "m.json").read_text())
    assert list(raw["result"][0]) == ["z", "a"]
    assert raw["checksum"] == marker_checksum({"result": [{"a": 2, "z": 1}]})
    assert list(read_marker(store, "m.json")["result"][0]) == ["z", "a"]


@pytest.mark.parametrize(
    "damage",
    [
        lambda text: text[: len(text) // 2],  # cut short
        lambda text: text.replace('"scene-0061"', '"scene-0062"'),  # edited
        lambda text: "[1, 2]",  # not an object
        lambda text: json.dumps({k: v for k, v in json.loads(text).items() if k != "checksum"}),
    ],
)
def test_a_damaged_marker_is_not_trusted_and_says_so(damage, tmp_path, caplog):
    store = Store(tmp_path)
    write_marker(store, "m.json", {"scene": "scene-0061"})
    path = tmp_path / "m.json"
    path.write_text(damage(path.read_text()))
    with caplog.at_level(logging.WARNING):
        assert read_marker(store, "m.json", "converting the scene again") is None
    assert f"{path}: damaged done marker; converting the scene again" in caplog.text
