"""Parsed nuScenes map expansions, cached beside the table index and shared by workers.

Parsing a real-size expansion (45 MB of JSON, 185,000 nodes) takes about a second in
every process that meets the location. The parsed map is kept instead in
``<cache>/nuscenes-map/<key>/``, one set of files per layer:

* ``<layer>.bounds.npy`` (n, 4) float64: each geometry's bounding box (m, world frame);
* ``<layer>.offsets.npy`` (n + 1,) int64: where each geometry's WKB starts in
  ``<layer>.wkb``, the geometries' WKB one after the other (coordinates exact, float64);
* ``elements.<array>.npy`` and ``elements.ids.json``: the map's vector elements
  (:class:`~nova_data.map_elements.MapElements`: classes, stable ids, flat points, bounds
  and lane graph) and their source ids, so the ``map_vec_*`` columns need no parse either;
* ``map.json``: the format, location, the expansion's fingerprint, the repairs the parse
  made (logged again on every load, as a parse would) and each file's size and sha256.

The key hashes the expansion file's name (its location) and fingerprint (as the table
index's: size, mtime, first and last MiB, or every byte) and :data:`MAP_CACHE_FORMAT`.
Opening reads the files (a few MB) and checks their sha256; geometries stay WKB until a
scene's region query decodes the few hundred it meets (:meth:`VectorMap.from_wkb`), so a
worker's start-up does not grow with the city's size. A cache that fails its check is
discarded with a warning and rebuilt; the folder is written atomically
(:mod:`nova_data.storage.cache_dir`).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from nova_data.errors import SourceError
from nova_data.log_objects import VectorMap
from nova_data.map_elements import MapElements
from nova_data.sources.nuscenes.map_expansion import load_vector_map
from nova_data.storage.cache_dir import (
    CorruptCacheError,
    discard_folder,
    file_fingerprint,
    publish_folder,
    read_verified,
)

__all__ = ["MAP_CACHE_FORMAT", "cached_vector_map"]

log = logging.getLogger(__name__)
# Bump when the parse (map_expansion.py) or these files change meaning.
MAP_CACHE_FORMAT = 3  # 3: the vector elements (2: files checked by CRC-32C; 1: by sha256)
_META = "map.json"


def cached_vector_map(path: Path, cache_dir: Path, fingerprint: str = "quick") -> VectorMap:
    """The vector map of the expansion file ``path``, from ``cache_dir`` or parsed and
    cached there; errors of the expansion name its file (SourceError)."""
    path = Path(path)
    prints = file_fingerprint(path, fingerprint)
    # The file name is the location: two locations never share a cache, even with equal bytes.
    key_text = json.dumps(
        {"format": MAP_CACHE_FORMAT, "name": path.name, "map": prints}, sort_keys=True
    )
    key = hashlib.sha256(key_text.encode()).hexdigest()[:32]
    root = Path(cache_dir) / "nuscenes-map"
    folder = root / key
    if (folder / _META).is_file():
        try:
            return _load(folder, prints)
        except CorruptCacheError as exc:
            log.warning("%s: %s; parsing the map expansion again", folder, exc)
            discard_folder(folder, "cached map")
    vmap = load_vector_map(path)  # logs its repairs

    def fill(tmp: Path) -> dict[str, Any]:
        for layer in vmap.layers:
            bounds, offsets, blob = vmap.to_wkb(layer)
            np.save(tmp / f"{layer}.bounds.npy", bounds)
            np.save(tmp / f"{layer}.offsets.npy", offsets)
            (tmp / f"{layer}.wkb").write_bytes(blob)
        for name, array in vmap.elements.to_arrays().items():
            np.save(tmp / f"elements.{name}.npy", array)
        (tmp / "elements.ids.json").write_text(json.dumps(list(vmap.elements.ids)))
        return {
            "format": MAP_CACHE_FORMAT,
            "source": str(path.resolve()),
            "map": prints,
            "location": vmap.location,
            "layers": list(vmap.layers),
            "repairs": list(vmap.repairs),
        }

    if publish_folder(root, key, fill, _META, "cached map"):
        _drop_stale(root, key, str(path.resolve()))
    return vmap


def _load(folder: Path, prints: dict[str, Any]) -> VectorMap:
    try:
        meta = json.loads((folder / _META).read_text())
    except (OSError, ValueError) as exc:
        raise CorruptCacheError(f"{_META} unreadable ({exc})") from None
    if meta.get("format") != MAP_CACHE_FORMAT or meta.get("map") != prints:
        raise CorruptCacheError(f"{_META} does not describe this map expansion")
    files = meta.get("files", {})
    layers = {}
    try:
        for layer in meta["layers"]:
            arrays = []
            for suffix in ("bounds", "offsets"):
                raw = read_verified(folder, f"{layer}.{suffix}.npy", files[f"{layer}.{suffix}.npy"])
                arrays.append(np.load(io.BytesIO(raw), allow_pickle=False))
            blob = read_verified(folder, f"{layer}.wkb", files[f"{layer}.wkb"])
            layers[layer] = (arrays[0], arrays[1], blob)
    except KeyError as exc:
        raise CorruptCacheError(f"{_META} lists no {exc.args[0]}") from None
    except ValueError as exc:
        raise CorruptCacheError(f"a layer file is not a NumPy array ({exc})") from None
    elements = _load_elements(folder, files)
    repairs = tuple(meta.get("repairs", ()))
    for message in repairs:
        log.warning("%s: %s", meta.get("source"), message)
    try:
        vmap = VectorMap.from_wkb(meta["location"], layers, repairs)
    except SourceError as exc:  # offsets that do not fit: not the files that were written
        raise CorruptCacheError(str(exc)) from None
    vmap.elements = elements
    return vmap


def _load_elements(folder: Path, files: dict[str, Any]) -> MapElements:
    """The cached vector elements (CorruptCacheError when a file is missing or they do
    not fit together)."""
    try:
        arrays = {}
        for name in MapElements.ARRAYS:
            raw = read_verified(folder, f"elements.{name}.npy", files[f"elements.{name}.npy"])
            arrays[name] = np.load(io.BytesIO(raw), allow_pickle=False)
        raw = read_verified(folder, "elements.ids.json", files["elements.ids.json"])
        ids = json.loads(raw)
        return MapElements.from_arrays(arrays, ids)
    except KeyError as exc:
        raise CorruptCacheError(f"{_META} lists no {exc.args[0]}") from None
    except (ValueError, TypeError) as exc:
        raise CorruptCacheError(f"the vector elements do not read back ({exc})") from None


def _drop_stale(root: Path, key: str, source: str) -> None:
    """Delete the caches of older versions of the same expansion file."""
    for other in root.iterdir():
        if other.name == key or other.name.startswith("."):
            continue
        try:
            meta = json.loads((other / _META).read_text())
        except (OSError, ValueError):
            continue
        if meta.get("source") == source:
            log.info("%s: removing the cache of an older version of this map", other)
            discard_folder(other, "cached map")
