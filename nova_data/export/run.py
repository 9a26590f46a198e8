"""``nova-data export``: shards -> conversation datasets for vision-language trainers.

An export is split into parts of ``part_records`` consecutive records of one split, in
the dataset's order. A part is written whole or not at all (a temporary file renamed
into place, then a marker in ``OUT/.export/`` that lists the sha256 of everything the
part wrote); a rerun skips the parts whose marker and files check out and redoes the
others, so an export interrupted at any point and run again gives the same bytes as one
that was not. The files a trainer reads are assembled from the parts at the end, each
renamed into place when whole. Parts run in ``workers`` processes; the output does not
depend on how many.

Layouts (docs/export.md): ``llava`` (``OUT/<split>.json`` + ``OUT/images/``),
``sharegpt`` (LLaMA-Factory: ``OUT/<split>.json``, ``OUT/dataset_info.json``, images) and
``hf`` (a Hugging Face datasets folder: ``OUT/data/<split>-*.parquet`` + ``README.md``).
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import multiprocessing
import re
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nova_data.contract.manifest import Manifest
from nova_data.engine import limit_threads
from nova_data.errors import ConfigError, ShardError
from nova_data.export import formats
from nova_data.export.config import FORMATS, ExportConfig
from nova_data.export.conversation import VIEWS, has_map_text, load_template
from nova_data.export.files import HF_SPLITS, sha256_file, write_atomic
from nova_data.export.tokens import TokenCounter
from nova_data.reading.dataset import ShardDataset, read_manifest
from nova_data.storage.build_lock import build_lock
from nova_data.storage.confine import inside
from nova_data.storage.done_markers import read_marker, write_marker
from nova_data.storage.store import Store

__all__ = ["FORMATS", "ExportConfig", "ExportResult", "export"]

log = logging.getLogger(__name__)
_STATE = ".export"


@dataclass
class ExportResult:
    out: Path
    records: dict[str, int]  # per split (the dataset's names)
    parts_done: int  # parts written by this run
    parts_reused: int  # parts a previous run had finished
    files: list[str] = field(default_factory=list)  # what a trainer reads, relative to out
    token_report: dict[str, Any] | None = None


def _settings(cfg: ExportConfig, manifest: Manifest) -> dict[str, Any]:
    """What the export's bytes depend on (not workers): a rerun must match it."""
    template = load_template(cfg.template)
    return {
        "format": 1,
        "to": cfg.to,
        "splits": list(cfg.splits),
        "limit": cfg.limit,
        "template": hashlib.sha256(json.dumps(template.raw, sort_keys=True).encode()).hexdigest(),
        "views": [v for v in VIEWS if v in cfg.views],
        "waypoints": cfg.waypoints,
        **({"map_text": True} if cfg.map_text else {}),  # absent: exports made before it
        "part_records": cfg.part_records,
        "tokenizer": None if cfg.tokenizer is None else sha256_file(Path(cfg.tokenizer)),
        "dataset": manifest.parts_digest or manifest.config_hash or None,
    }


def _plan(cfg: ExportConfig, manifest: Manifest) -> list[dict[str, Any]]:
    """The parts of the export: (split, part number, first and last record index)."""
    # Parquet shards only: the MCAP mirror of --format both holds the same records.
    parquet = [sh for sh in manifest.shards if sh.format == "parquet"]
    splits = cfg.splits or tuple(s for s in HF_SPLITS if any(sh.split == s for sh in parquet))
    tasks = []
    for split in splits:
        n = sum(sh.rows for sh in parquet if sh.split == split)
        if cfg.limit is not None:
            n = min(n, cfg.limit)
        count = -(-n // cfg.part_records)
        for k in range(count):
            start = k * cfg.part_records
            stop = min(n, start + cfg.part_records)
            tasks.append({"split": split, "part": k, "parts": count, "start": start, "stop": stop})
    return tasks


def _marker_path(out: Path, task: dict[str, Any]) -> Path:
    return out / _STATE / f"{task['split']}-{task['part']:05d}.done.json"


def _finished(out: Path, task: dict[str, Any]) -> dict[str, Any] | None:
    """The part's marker when it is this task's and every file it lists (inside ``out``)
    checks out; else None (the part is redone)."""
    path = _marker_path(out, task)
    marker = read_marker(Store(out), str(path.relative_to(out)), "redoing the part")
    if marker is None:
        return None
    problem = _marker_problem(marker, task)
    if problem is not None:
        log.warning("%s: %s; redoing the part", path, problem)
        return None
    for name, digest in marker["files"].items():
        try:
            file = inside(out, name, what=f"file listed in {path}", root_name="--out")
        except ShardError as exc:
            log.warning("%s; redoing the part", exc)
            return None
        if not file.is_file() or sha256_file(file) != digest:
            log.warning("%s: %s is missing or changed; redoing the part", path, name)
            return None
    return marker


def _marker_problem(marker: Any, task: dict[str, Any]) -> str | None:
    """What makes ``marker`` not a done marker of ``task``, or None."""
    if not isinstance(marker, dict) or marker.get("task") != task:
        return "not the marker of this part"
    files = marker.get("files")
    if not isinstance(files, dict) or not files:
        return "lists no files"
    if not all(isinstance(d, str) and re.fullmatch(r"[0-9a-f]{64}", d) for d in files.values()):
        return "a listed file's sha256 is not one"
    if not isinstance(marker.get("tokens"), dict):
        return "holds no token counts"
    return None


@functools.lru_cache(maxsize=4)
def _split_dataset(
    shards: Path, split: str, columns: tuple[str, ...], digest: str | None
) -> ShardDataset:
    """One split's records, opened once per process: the parts of a split share its
    footers, row-group cache and the shards' sha256 checks. ``digest`` (the manifest's
    parts digest) keys it too: a folder rebuilt in place is opened again."""
    return ShardDataset(shards, split=split, transform=None, columns=list(columns))


def _run_part(cfg: ExportConfig, task: dict[str, Any], meta: dict[str, Any]) -> dict[str, Any]:
    """Write one part and its marker; returns the marker."""
    template = load_template(cfg.template)
    counter = TokenCounter(cfg.tokenizer)
    columns = tuple(formats.columns_needed(cfg.views, cfg.waypoints, cfg.map_text))
    ds = _split_dataset(cfg.shards, task["split"], columns, meta["dataset"])
    records = (ds[i] for i in range(task["start"], task["stop"]))
    writer = formats.writer(cfg, template, meta)
    files, tokens = writer.write_part(records, task, counter)
    marker = {"task": task, "files": files, "tokens": tokens}
    write_marker(Store(cfg.out), str(_marker_path(cfg.out, task).relative_to(cfg.out)), marker)
    return marker


def _check_map_text(cfg: ExportConfig, manifest: Manifest) -> None:
    """ConfigError unless the shards hold vectors and the template words them."""
    if formats.dataset_meta(manifest)["map_reach_m"] is None:
        raise ConfigError(
            f"--map-text: {cfg.shards} holds no vector-map columns (contract "
            f"v{manifest.schema_version}); build the shards with --map-vectors"
        )
    template = load_template(cfg.template)
    if not has_map_text(template):
        raise ConfigError(
            f"--map-text: {template.source} has no map_text / map_phrases keys or no "
            "{map_text} in its user turn"
        )


def _apart(shards: Path, out: Path) -> None:
    """ConfigError when ``out`` is the shards' folder, inside it, or holds it."""
    a, b = shards.resolve(), out.resolve()
    if a == b or a in b.parents or b in a.parents:
        raise ConfigError(f"--out {out}: must be apart from the shards' folder {shards}")


def export(cfg: ExportConfig) -> ExportResult:
    """Export the shards at ``cfg.shards`` to ``cfg.out`` (resumable; see the module doc)."""
    manifest = read_manifest(cfg.shards)
    out = Path(cfg.out)
    settings = _settings(cfg, manifest)
    _apart(Path(cfg.shards), out)
    if cfg.map_text:
        _check_map_text(cfg, manifest)
    state = out / _STATE / "settings.json"
    if state.is_file():
        try:
            previous = json.loads(state.read_text())
        except ValueError:
            previous = None
        if previous != settings:
            raise ConfigError(
                f"{out}: holds an export with other settings ({state}); "
                "remove it or choose another --out"
            )
    elif out.exists() and any(out.iterdir()):
        raise ConfigError(f"{out}: exists and is not an export folder; choose another --out")
    with build_lock(out, state=_STATE, command="nova-data export"):
        for stale in out.rglob(".*.tmp-*"):  # left by a killed run: never part of an export
            stale.unlink()
        Store(out).remove_partials(_STATE)  # a done marker a kill cut short (done_markers)
        write_atomic(state, json.dumps(settings, indent=1, sort_keys=True).encode())
        return _export(cfg, manifest, settings)


def _export(cfg: ExportConfig, manifest: Manifest, settings: dict[str, Any]) -> ExportResult:
    out = Path(cfg.out)
    tasks = _plan(cfg, manifest)
    if not tasks:
        raise ShardError(f"{cfg.shards}: no records in the splits asked for")
    meta = formats.dataset_meta(manifest)
    markers: dict[tuple[str, int], dict[str, Any]] = {}
    todo = []
    for task in tasks:
        done = _finished(out, task)
        if done is not None:
            markers[(task["split"], task["part"])] = done
        else:
            todo.append(task)
    reused = len(markers)
    if cfg.workers == 1 or len(todo) <= 1:
        for task in todo:
            markers[(task["split"], task["part"])] = _run_part(cfg, task, meta)
    else:
        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=cfg.workers, mp_context=context, initializer=limit_threads
        ) as pool:
            futures = [(t, pool.submit(_run_part, cfg, t, meta)) for t in todo]
            for task, future in futures:
                markers[(task["split"], task["part"])] = future.result()
    ordered = [markers[(t["split"], t["part"])] for t in tasks]
    template = load_template(cfg.template)
    writer = formats.writer(cfg, template, meta)
    files = writer.finish(ordered, manifest, settings)
    records: dict[str, int] = {}
    for t in tasks:
        records[t["split"]] = records.get(t["split"], 0) + t["stop"] - t["start"]
    report = formats.token_report(ordered, TokenCounter(cfg.tokenizer).label)
    summary = {
        "settings": settings,
        "records": records,
        "files": {name: sha256_file(out / name) for name in files},
        "token_report": report,
    }
    write_atomic(out / "export.json", json.dumps(summary, indent=1, sort_keys=True).encode())
    return ExportResult(out, records, len(todo), reused, files, report)
