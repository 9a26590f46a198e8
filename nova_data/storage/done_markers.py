"""Done markers: how every resumable job here records a finished piece of work.

build-shards writes one per scene (``<out>/.state/<scene>.json``), the town's exporters
one per scene (``<out>.partial/.state/scenes/<i>.json``) and ``nova-data export`` one per
part (``<out>/.export/<split>-<part>.done.json``), each once the piece's files are all
published; a rerun skips the pieces whose marker reads back whole and does the rest.

A marker is a JSON object with a ``checksum`` key: the sha256 of the other keys,
serialised with sorted keys. It is published whole (``Store.write_text``: a temporary
file renamed into place, or an upload), so a marker that does not parse, is not an
object, or does not match its checksum was damaged outside the writing process (a
machine crash, a hand edit): it is reported and not trusted, and the piece is done
again.
"""

from __future__ import annotations

import hashlib
import json
import logging
from typing import Any

from nova_data.storage.store import Store

__all__ = ["marker_checksum", "read_marker", "write_marker"]

log = logging.getLogger(__name__)


def marker_checksum(body: dict[str, Any]) -> str:
    """sha256 (hex) of ``body`` serialised as JSON with sorted keys."""
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def write_marker(store: Store, rel: str, body: dict[str, Any], *, sort_keys: bool = True) -> None:
    """Publish ``body`` with its checksum at ``rel`` of ``store``. ``sort_keys=False``
    keeps the keys in their own order in the file (the checksum does not depend on it)."""
    marker = {**body, "checksum": marker_checksum(body)}
    store.write_text(rel, json.dumps(marker, sort_keys=sort_keys))


def read_marker(store: Store, rel: str, redo: str = "doing it again") -> dict[str, Any] | None:
    """The body of the marker at ``rel`` (without its checksum), or None when there is
    none, or when it is damaged (logged as a warning that ends with ``redo``)."""
    if not store.exists(rel):
        return None
    try:
        body = json.loads(store.read_text(rel))
    except (OSError, ValueError):
        body = None
    if not isinstance(body, dict) or body.pop("checksum", None) != marker_checksum(body):
        log.warning("%s: damaged done marker; %s", store.path(rel), redo)
        return None
    return body
