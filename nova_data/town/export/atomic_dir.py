"""Write a dataset folder atomically, and resume one whose writer was killed.

The tree is built under ``<out>.partial`` and renamed into place when every scene is in,
so a reader never sees half a dataset. A synthesis of 160 full-size scenes takes ~40 min
and ~36 GB, so a killed one is not started over: each scene job, once its files are
written, saves its result (the table rows the main process collects) as a done marker
(nova_data.storage.done_markers, as build-shards' scenes) at
``<out>.partial/.state/scenes/<i>.json``, and the next run with the same settings
(``.state/key.json``) renders only the scenes without a whole one. Scene files are named
by scene and timestamp, so a scene a kill cut short is simply written again over its own
files, and the finished tree is byte-identical to an uninterrupted run's (tested). A
``.partial`` written with other settings, or by another release, is discarded.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

from nova_data.engine import Jobs, map_scenes
from nova_data.errors import ConfigError
from nova_data.storage.done_markers import read_marker, write_marker
from nova_data.storage.store import Store
from nova_data.town.config import DRIVE_REVISION, TownConfig
from nova_data.version import __version__

__all__ = [
    "export_scenes",
    "finish_output",
    "map_scenes_resumable",
    "start_output",
    "town_output_key",
]

log = logging.getLogger(__name__)
_STATE = ".state"


def town_output_key(fmt: str, config: TownConfig, seed: int, scenes: int, **extra) -> dict:
    """What fixes an export's bytes, for ``start_output``: the format and its options
    (``extra``), the town config, seed, scene count, drive revision and release."""
    return {
        "format": fmt,
        **extra,
        "config": asdict(config),
        "seed": seed,
        "scenes": scenes,
        "drive_revision": DRIVE_REVISION,
        "release": __version__,
    }


def start_output(out_dir: Path, scenes: int, key: dict[str, Any]) -> Path:
    """The temporary folder to write into; refuses a non-empty ``out_dir`` (left untouched).

    ``key``: JSON-serialisable settings that fix the output's bytes (format, config, seed,
    scene count, release). A ``.partial`` left with the same key is kept, to resume.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise ConfigError(f"{out_dir}: already exists and is not empty; choose a new --out")
    if scenes < 1:
        raise ConfigError(f"scenes: must be at least 1, got {scenes}")
    tmp = out_dir.with_name(out_dir.name + ".partial")
    key_file = tmp / _STATE / "key.json"
    # Round-trip the key so that tuples compare equal to the lists the file holds.
    wanted = json.loads(json.dumps(key))
    if _read_key(key_file) == wanted:
        return tmp
    if tmp.exists():
        log.warning("%s: not left by a run with these settings and release; discarding it", tmp)
        shutil.rmtree(tmp)
    (tmp / _STATE / "scenes").mkdir(parents=True)
    _write_json_atomic(key_file, wanted)
    return tmp


def map_scenes_resumable(
    tmp: Path,
    setup: Callable[..., Any],
    setup_args: tuple,
    job: Callable[[Any, int], Any],
    scenes: int,
    workers: int,
) -> Iterator[Any]:
    """Yield ``job(setup(*setup_args), i)`` for i in 0..scenes-1, in order, as
    ``engine.map_scenes`` does, but a scene whose result an earlier run saved under
    ``tmp`` is yielded from that file instead of being run again. ``job``'s result must
    survive JSON (tuples come back as lists)."""
    saved = _saved_results(tmp, scenes)
    todo = [i for i in range(scenes) if i not in saved]
    if saved:
        log.info("%s: resuming, %d of %d scenes already written", tmp, len(saved), scenes)
    fresh: Iterator[Any] = iter(())
    if todo:
        jobs = Jobs(_saving_setup, (setup, setup_args, job, tmp, todo), _saving_job, len(todo))
        fresh = map_scenes(jobs, workers)
    for i in range(scenes):
        yield saved[i] if i in saved else next(fresh)


def export_scenes(
    out_dir: Path,
    key: dict[str, Any],
    scenes: int,
    setup: Callable[..., Any],
    setup_args: tuple,
    job: Callable[[Any, int], Any],
    workers: int,
    progress: Callable[[int], None] | None,
) -> Path:
    """An export whose scenes are all its files: each ``job(setup(*setup_args, tmp), i)``
    writes scene i under the temporary folder (resumable, :func:`map_scenes_resumable`);
    ``progress(n)`` after each; the folder is moved into place as ``out_dir`` at the end."""
    tmp = start_output(out_dir, scenes, key)
    jobs = map_scenes_resumable(tmp, setup, (*setup_args, tmp), job, scenes, workers)
    for i, _ in enumerate(jobs):
        if progress is not None:
            progress(i + 1)
    return finish_output(tmp, out_dir)


def finish_output(tmp: Path, out_dir: Path) -> Path:
    """Move the finished ``tmp`` into place as ``out_dir`` (an empty ``out_dir`` is
    replaced), without its resume state."""
    out_dir = Path(out_dir)
    shutil.rmtree(tmp / _STATE, ignore_errors=True)
    if out_dir.exists():
        out_dir.rmdir()
    os.replace(tmp, out_dir)
    return out_dir


def _saving_setup(setup, setup_args, job, tmp: Path, todo: list[int]) -> dict[str, Any]:
    return {"ctx": setup(*setup_args), "job": job, "tmp": tmp, "todo": todo}


def _saving_job(state: dict[str, Any], k: int) -> Any:
    """Run scene ``todo[k]`` and save its result once its files are all written."""
    i = state["todo"][k]
    result = state["job"](state["ctx"], i)
    # Keys in their own order: the rows are written out again as they come back.
    write_marker(Store(state["tmp"]), _result_rel(i), {"result": result}, sort_keys=False)
    return result


def _saved_results(tmp: Path, scenes: int) -> dict[int, Any]:
    store = Store(tmp)
    results = {}
    for i in range(scenes):
        # A damaged marker (only a crash of the machine, not of the process, can leave
        # one) is reported, and that scene is written again.
        done = read_marker(store, _result_rel(i), f"scene {i} is written again")
        if done is not None:
            results[i] = done["result"]
    return results


def _result_rel(i: int) -> str:
    return f"{_STATE}/scenes/{i:06d}.json"


def _read_key(path: Path) -> Any:
    """The key a ``.partial`` was started with; None if there is none to read."""
    try:
        return _read_json(path)
    except (OSError, ValueError):
        return None


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text())


def _write_json_atomic(path: Path, content: Any) -> None:
    part = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    part.write_text(json.dumps(content))
    os.replace(part, path)
