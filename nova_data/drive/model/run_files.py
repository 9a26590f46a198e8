"""The files of a training run that a kill must not break: ``checkpoint.pt`` and
``metrics.jsonl``; a checkpoint read back as another run's starting weights; the record
config a run's inputs were built with; and a run packed (weights alone) to be shared.

A run is killed at any moment (Ctrl-C, a pre-empted node, a full disk) and resumed with
``--resume``; ``nova-data score`` may read the checkpoint while the run still writes it.
So the checkpoint is published whole (written beside it, then renamed over it), and on
resume the metrics keep exactly the rows of the steps the checkpoint holds.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path
from typing import IO

import torch

from nova_data.drive.model.heads import AUX_HEADS
from nova_data.errors import ConfigError

__all__ = [
    "ADDABLE_PARTS",
    "load_init_weights",
    "open_metrics",
    "pack_run",
    "run_record_config",
    "save_checkpoint",
]

log = logging.getLogger(__name__)


def save_checkpoint(state: dict, path: Path) -> None:
    """``torch.save(state)`` to ``path``, atomically: a reader sees the old file or the
    new one, never part of one. The temporary file is ``<path>.partial``; one a kill left
    behind is overwritten by the next save."""
    path = Path(path)
    tmp = path.with_name(path.name + ".partial")
    try:
        torch.save(state, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def open_metrics(path: Path, resume_step: int | None) -> IO[str]:
    """The run's ``metrics.jsonl``, open for appending one JSON row per line, each row
    flushed as written (line-buffered), so what a kill leaves is at most one cut line.

    ``resume_step`` None: a new run, the file starts empty. Otherwise the step the
    checkpoint holds (0 for none): rows of later steps (written after the last checkpoint
    by the killed run, to be trained again) are dropped, and so is a cut last line. A bad
    line anywhere else is an error that names the file and the line.
    """
    path = Path(path)
    if resume_step is None or not path.is_file():
        return open(path, "w", buffering=1)
    lines = path.read_text().splitlines()
    kept, later = [], 0
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            if number == len(lines):
                log.warning("%s: dropping its cut last line (the run was killed mid-write)", path)
                continue
            raise ConfigError(f"{path}: line {number} is not a JSON row ({exc})") from exc
        if int(row.get("step", 0)) <= resume_step:
            kept.append(line)
        else:
            later += 1
    if later:
        log.info("%s: resuming at step %d, %d later rows dropped", path, resume_step, later)
    tmp = path.with_name(path.name + ".partial")
    tmp.write_text("".join(line + "\n" for line in kept))
    os.replace(tmp, path)
    return open(path, "a", buffering=1)


def read_checkpoint(path: Path, device="cpu", need: tuple[str, ...] = ("model",)) -> dict:
    """A checkpoint's dict (tensors only: ``weights_only``), or ConfigError naming the file.

    ``need``: keys it must hold. Garbage, a truncated file, a file of another kind or one
    without the keys is an error that says so, never a raw unpickling traceback.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no checkpoint there")
    try:
        state = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises several types for a damaged file
        raise ConfigError(
            f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(state, dict) or not isinstance(state.get("model"), dict):
        raise ConfigError(f"{path}: not a nova-data checkpoint (no 'model' state dict)")
    missing = [k for k in need if k not in state]
    if missing:
        raise ConfigError(f"{path}: checkpoint lacks {missing}")
    return state


def load_weights(model: torch.nn.Module, state: dict, path: Path, strict: bool = True):
    """``model.load_state_dict``, with a mismatch named as the checkpoint's fault."""
    try:
        return model.load_state_dict(state, strict=strict)
    except RuntimeError as exc:  # a missing, unexpected or reshaped parameter
        raise ConfigError(f"{path}: its weights do not fit this model: {exc}") from None


# Parts a run may add to the weights it starts from (--init); they start fresh: the
# colour pool and every auxiliary head (heads.py).
ADDABLE_PARTS = ("colour_pool.", *(f"{name}_head." for name in AUX_HEADS))


def load_init_weights(model: torch.nn.Module, path: Path, device) -> set[str]:
    """Start from another run's weights. A part this run adds (the colour pool, an
    auxiliary head) starts fresh; any other difference in the parameters is an error
    that names the checkpoint. Returns the names of the fresh parameters."""
    state = read_checkpoint(path, device)["model"]
    missing, unexpected = load_weights(model, state, path, strict=False)
    other = [k for k in missing if not k.startswith(ADDABLE_PARTS)] + list(unexpected)
    if other:
        raise ConfigError(
            f"init {path}: its weights do not fit this model (differing: {', '.join(other[:6])}"
            f"{' ...' if len(other) > 6 else ''}); train with the same model options"
        )
    return set(missing)


def run_record_config(run: Path) -> dict:
    """The record config (a dict, as in a manifest) of the shards a run was trained on:
    from the run's config.json, or, for runs trained before config.json held it, from the
    manifest of its first training folder (several folders share one record config: the
    dataset checks it). ConfigError naming the run and the folder when neither has it."""
    config = json.loads((run / "config.json").read_text())
    if "record" in config:
        return config["record"]
    data = config["train"]["data"]
    first = Path(data if isinstance(data, str) else data[0])
    manifest = first / "manifest.json"
    if not manifest.is_file():
        raise ConfigError(
            f"{run}: its config.json predates the record config in it, and the manifest "
            f"of its training shards ({manifest}) is not there to read it from"
        )
    return json.loads(manifest.read_text())["config"]["record"]


def pack_run(run: Path, out: Path) -> Path:
    """A copy of the training run ``run`` to share or ship: ``config.json`` (with the record
    config in it, read from the training manifest for a run from before config.json held
    it), ``summary.json`` and ``metrics.jsonl`` as they are, and ``checkpoint.pt`` with the
    model's weights and step alone (no optimizer state: about a third of the size). It
    scores, loads as a Policy and starts another run (``--init``) as the run does; it
    cannot be resumed. Written beside ``out`` and renamed into place; refuses an ``out``
    that exists. Returns ``out``."""
    run, out = Path(run), Path(out)
    if out.exists():
        raise ConfigError(f"{out}: already exists; choose a new folder to pack {run} into")
    config = json.loads((run / "config.json").read_text())
    config["record"] = run_record_config(run)
    state = read_checkpoint(run / "checkpoint.pt", need=("model", "step"))
    tmp = out.with_name(out.name + ".partial")
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        (tmp / "config.json").write_text(json.dumps(config, indent=1))
        for name in ("summary.json", "metrics.jsonl"):
            if (run / name).is_file():
                (tmp / name).write_bytes((run / name).read_bytes())
        torch.save({"model": state["model"], "step": state["step"]}, tmp / "checkpoint.pt")
        os.replace(tmp, out)
    finally:
        if tmp.exists():  # a failed pack leaves no half folder
            shutil.rmtree(tmp)
    return out
