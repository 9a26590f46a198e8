"""``nova-data train``: seeded, resumable training of NovaDrive on nova-data shards.

Adam (paper: lr 2e-4, batch 32). Each epoch's order is a permutation drawn from (seed,
epoch), so a resumed run skips exactly the batches already seen. Checkpoints hold plain
state dicts (no pickled objects) and load with ``torch.load(weights_only=True)``. On a GPU:
bfloat16 autocast, and data parallel under torchrun (WORLD_SIZE > 1).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

from nova_data.drive.model.balance import StartBalance, SteerBalance
from nova_data.drive.model.config import LIGHT_CLASSES, PRESETS, ModelConfig, apply_ablation
from nova_data.drive.model.heads import AUX_HEADS, light_loss
from nova_data.drive.model.light_labels import FolderTagged, LightLabels, inverse_sqrt_class_weights
from nova_data.drive.model.losses import LossWeights, coded_actions, target_actions, total_loss
from nova_data.drive.model.novadrive import NovaDrive
from nova_data.drive.model.run_files import (
    load_init_weights,
    load_weights,
    open_metrics,
    read_checkpoint,
    save_checkpoint,
)
from nova_data.drive.model.train_config import TrainConfig
from nova_data.drive.model.validation import evaluate, to_device
from nova_data.errors import ConfigError, ShardError
from nova_data.features.goals import GoalTokenizer
from nova_data.reading.dataset import ShardDataset, collate, remote_cache, to_tensors
from nova_data.reading.goal_view import GoalView, shards_goal_mode

__all__ = ["TrainConfig", "learning_rate", "model_config_for", "train"]


# Off only in the test that compares the reader-only steps with the whole model's.
READER_ONLY_STEPS = True


class _EpochSampler(Sampler):
    """A permutation per (seed, epoch), starting ``skip`` samples in (for resume)."""

    def __init__(
        self, n: int, seed: int, epoch: int, skip: int = 0, rank: int = 0, world: int = 1
    ) -> None:
        self.order = np.random.default_rng([seed, epoch]).permutation(n)[rank::world][skip:]

    def __iter__(self):
        return iter(int(i) for i in self.order)

    def __len__(self) -> int:
        return len(self.order)


def learning_rate(cfg: TrainConfig, step: int, total_steps: int) -> float:
    """The learning rate of optimiser step ``step`` (0-based) of ``total_steps``. A
    function of the two alone, so a resumed run with the same ``--steps`` continues the
    same schedule."""
    lr = cfg.optim.lr
    if cfg.optim.lr_schedule == "constant" or total_steps <= 1:
        return lr
    floor = lr / 20.0
    progress = min(step / (total_steps - 1), 1.0)
    return floor + (lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def model_config_for(
    preset: str,
    manifest: dict,
    ablation: str | None,
    *,
    ego_history: bool = False,
    ego_min_stop_steps: int = 1,
    goal_skip: bool = False,
    colour_pool: bool = False,
    heads: tuple[str, ...] = (),
    light_from: str = "act",
    goal_mode: str | None = None,
) -> ModelConfig:
    """The preset sized to the shards' dimensions (from their manifest), with the
    auxiliary ``heads`` (names in heads.AUX_HEADS), its goal vocabulary that of
    ``goal_mode``'s built-in tokenizer (None: the shards' mode)."""
    dims = manifest.dims
    mode = goal_mode or shards_goal_mode(manifest)
    if manifest.normalisation is None:
        raise ConfigError("these shards' manifest has no normalisation: rebuild them")
    if ego_history and "past_steps" not in dims:
        raise ConfigError(
            f"ego_history: these shards are record contract v{manifest.schema_version} "
            "and have no past_speed_mps (contract v2 added it); rebuild them"
        )
    base = replace(
        PRESETS[preset],
        goal_k=dims["goal_k"],
        goal_vocab=GoalTokenizer(dims["goal_k"], mode).vocab_size,
        rationale_k=dims["rationale_k"],
        map_layers=dims["map_layers"],
        depth_grid=dims["depth_grid"],
        v_max_mps=manifest.normalisation.v_max_mps,
        ego_history=ego_history,
        past_steps=dims.get("past_steps", PRESETS[preset].past_steps),
        ego_min_stop_steps=ego_min_stop_steps,
        goal_skip=goal_skip,
        colour_pool=colour_pool,
        **{f"{name}_head": name in heads for name in AUX_HEADS},
        light_from=light_from,
        future_steps=dims.get("future_steps", PRESETS[preset].future_steps),
    )
    return apply_ablation(base, ablation)


def _record_in_mode(record: dict, goal_mode: str) -> dict:
    """A manifest's record config with its goal mode set to ``goal_mode``."""
    return {**record, "goal": {**record.get("goal", {}), "mode": goal_mode}}


def _folders_json(data: Path | str | tuple[Path | str, ...]) -> str | list[str]:
    """The run's dataset folder(s) or URIs for config.json: one, or a list of them."""

    def one(d: Path | str) -> str:
        return str(d) if isinstance(d, str) and "://" in d else str(Path(d).resolve())

    if isinstance(data, (str, Path)):
        return one(data)
    return [one(d) for d in data]


def _subset_fraction(ds: ShardDataset, fraction: float) -> list[int]:
    """Indices of a deterministic ``fraction`` of the episodes (by hash of the episode id)."""
    ids = ShardDataset(
        ds.shards.roots,
        split="train",
        columns=["episode_id"],
        transform=None,
        cache_dir=ds.shards.cache.folder if ds.shards.cache else None,
    )
    keep = []
    for i in range(len(ids)):
        ep = ids[i]["episode_id"]
        if int(hashlib.sha256(ep.encode()).hexdigest()[:8], 16) / 0xFFFFFFFF < fraction:
            keep.append(i)
    return keep or [0]


@dataclass
class TrainData:
    """What a run trains and validates on. ``indices``: the train records it draws from
    (all, or the data-fraction ablation's episodes); ``view``: the goal prompt rewritten
    in another mode than the shards' (None: the shards' own); ``light_labels``: the
    light-ahead labels of a run with a light head (None otherwise)."""

    train: ShardDataset | FolderTagged
    val: ShardDataset | FolderTagged
    val_note: str
    manifest: object
    goal_mode: str
    view: GoalView | None
    indices: list[int]
    light_labels: LightLabels | None


def load_data(cfg: TrainConfig) -> TrainData:
    """The train and val datasets of ``cfg.data`` in the goal mode trained (val falls back
    to train, said in the summary, when the dataset has no val split)."""
    cache = remote_cache(cfg.data)
    train_ds = ShardDataset(cfg.data, split="train", pairs=True, cache_dir=cache)
    manifest = train_ds.shards.manifest
    goal_mode = cfg.model.goal_mode or shards_goal_mode(manifest)
    # Another goal mode than the shards': prompts and ids written again from the records'
    # goal columns (goal_view.py).
    view = (
        None
        if goal_mode == shards_goal_mode(manifest)
        else GoalView(goal_mode, goal_k=manifest.dims["goal_k"])
    )
    if view is not None:
        train_ds = ShardDataset(
            cfg.data, split="train", pairs=True, transform=view, cache_dir=cache
        )
    # The records' light state ahead (model/light_labels.py), train and val.
    light_labels = LightLabels(train_ds.shards.roots) if cfg.loss.light_loss else None
    indices = (
        _subset_fraction(train_ds, 0.25)
        if cfg.model.ablation == "data-fraction-0.25"
        else list(range(len(train_ds)))
    )
    try:
        val_ds = ShardDataset(
            cfg.data, split="val", pairs=True, transform=view or to_tensors, cache_dir=cache
        )
        val_note = "val split"
    except ShardError:  # no val shards: validate on train, and say so in the summary
        val_ds, val_note = train_ds, "train split (the dataset has no val split)"
    if light_labels is not None:  # each batch says which folder its records are from
        train_ds, val_ds = FolderTagged(train_ds), FolderTagged(val_ds)
    return TrainData(train_ds, val_ds, val_note, manifest, goal_mode, view, indices, light_labels)


def build_model_config(cfg: TrainConfig, data: TrainData) -> ModelConfig:
    """The model of ``cfg`` sized to ``data``'s shards, with each auxiliary head whose loss
    weight (``LossSettings.<name>_loss``) is above 0."""
    m = cfg.model
    return model_config_for(
        cfg.run.preset,
        data.manifest,
        m.ablation,
        ego_history=m.ego_history,
        ego_min_stop_steps=m.ego_min_stop_steps,
        goal_skip=m.goal_skip,
        colour_pool=m.colour_pool,
        heads=tuple(name for name in AUX_HEADS if getattr(cfg.loss, f"{name}_loss") > 0),
        light_from=m.light_from,
        goal_mode=data.goal_mode,
    )


class LossSetup:
    """The loss's fixed inputs, from the training records: the trained action target
    (losses.target_actions), the constant baseline (the mean target), the per-dimension
    scale of the action loss, the balancing weights and the light classes' weights.

    ``prepare(batch)`` turns a loader's batch into what the loss takes (retargeted, with
    its light labels); ``sample_weight(batch)`` gives the frames' loss weights (None when
    unweighted)."""

    def __init__(self, cfg: TrainConfig, data: TrainData, mcfg: ModelConfig) -> None:
        self.cfg, self.mcfg, self.light_labels = cfg, mcfg, data.light_labels
        # The future step is the record config's, from the manifest.
        self.step_s = data.manifest.future_step_s
        self.weights = LossWeights(
            smoothness=0.0 if cfg.model.ablation == "no-smoothness" else 0.1,
            **{name: getattr(cfg.loss, f"{name}_loss") for name in AUX_HEADS},
        )
        # The constant baseline predicts the mean training target; read just those columns.
        cols = ShardDataset(
            cfg.data,
            split="train",
            columns=["steer_rad", "speed_norm", "future_xyyaw", "future_valid"]
            + (["past_speed_mps"] if cfg.loss.balance_start else []),
            transform=None,
            cache_dir=remote_cache(cfg.data),
        )
        rows = [cols[i] for i in data.indices]
        actions = self.retarget(
            {
                "action": torch.tensor(
                    [[float(r["steer_rad"]), float(r["speed_norm"])] for r in rows]
                ),
                "future": torch.from_numpy(np.stack([r["future_xyyaw"] for r in rows])),
                "future_valid": torch.from_numpy(np.stack([r["future_valid"] for r in rows])),
            }
        )["action"]
        self.baseline = actions.mean(0)
        self.light_weight = None
        if data.light_labels is not None:
            self.light_weight = inverse_sqrt_class_weights(
                data.light_labels(
                    [r["record_id"] for r in rows], [cols.folder_of(i) for i in data.indices]
                ),
                len(LIGHT_CLASSES),
            )
        # Per-dimension standardisation of the action loss (losses.py says why), in the
        # space the loss compares the speed in.
        coded = coded_actions(actions, cfg.loss.speed_loss)
        self.action_scale = coded.std(0).clamp_min(1e-3) if len(actions) > 1 else torch.ones(2)
        power = cfg.loss.balance_steer
        self.steer_balance = SteerBalance(actions[:, 0].numpy(), power) if power else None
        self.start_balance = (
            StartBalance(
                np.stack([r["past_speed_mps"] for r in rows]),
                actions[:, 1].numpy() * mcfg.v_max_mps,
                cfg.loss.balance_start,
                min_stop_steps=cfg.model.ego_min_stop_steps,
            )
            if cfg.loss.balance_start
            else None
        )

    def retarget(self, batch: dict) -> dict:
        action = target_actions(
            batch["action"],
            batch["future"],
            batch["future_valid"],
            self.cfg.loss.speed_target,
            step_s=self.step_s,
            v_max_mps=self.mcfg.v_max_mps,
        )
        return {**batch, "action": action}

    def prepare(self, batch: dict) -> dict:
        if self.light_labels is not None:
            batch = {**batch, "light": self.light_labels(batch["record_id"], batch["folder"])}
        return self.retarget(batch)

    def sample_weight(self, batch: dict) -> torch.Tensor | None:
        w = None
        if self.steer_balance is not None:
            w = self.steer_balance(batch["action"][:, 0])
        if self.start_balance is not None:
            v_mps = batch["action"][:, 1] * self.mcfg.v_max_mps
            ws = self.start_balance(batch["past_speed"], v_mps)
            w = ws if w is None else w * ws
        return w

    def step_loss(self, net, cur: dict, prev: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss of a batch and its parts (losses.total_loss)."""
        out_cur = net(cur)
        with torch.no_grad():
            out_prev = net(prev) if self.weights.smoothness else None
        return total_loss(
            out_cur,
            cur,
            self.weights,
            prev_out=out_prev,
            v_max_mps=self.mcfg.v_max_mps,
            wheelbase_m=self.mcfg.wheelbase_m,
            action_scale=self.action_scale,
            sample_weight=self.sample_weight(cur),
            speed_space=self.cfg.loss.speed_loss,
            head_inputs={"light": self.light_weight},
        )

    def validate(self, model: NovaDrive, loader: DataLoader, device) -> dict[str, float]:
        return evaluate(
            model,
            loader,
            device,
            self.weights,
            self.baseline,
            self.action_scale,
            self.cfg.loss.speed_loss,
            self.prepare,
            {"light": self.light_weight},
        )


def build_model(cfg: TrainConfig, mcfg: ModelConfig, device) -> tuple[NovaDrive, set[str]]:
    """The model on ``device``, from ``cfg``'s init run when given; returns it and the
    names of the parameters the init run lacks (only those train with train_added_only)."""
    model = NovaDrive(mcfg).to(device)
    added: set[str] = set()
    init = cfg.init.init
    if init is not None:
        added = load_init_weights(model, init, device)
        if cfg.init.train_added_only:
            if not added:
                raise ConfigError(
                    f"train_added_only: this run adds nothing to {init} (add a part: "
                    "--future-loss, --colour-pool or --light-loss)"
                )
            for name, p in model.named_parameters():
                p.requires_grad_(name in added)
    return model, added


def _same_data(out: Path, cfg: TrainConfig) -> None:
    """ConfigError when ``--resume`` is given other ``--data`` than the run was trained
    on: its epochs' order and the skipped samples are of that data."""
    try:
        before = json.loads((out / "config.json").read_text())["train"]["data"]
    except (OSError, ValueError, KeyError, TypeError):
        return  # no readable config.json: nothing to compare (the checkpoint is checked)
    if before != _folders_json(cfg.data):
        raise ConfigError(
            f"{out}: was trained on {before}; --resume goes on with the same --data "
            "(start a new run, or --init from this one, to train on other data)"
        )


def _resume(ckpt_path: Path, model: NovaDrive, opt, device) -> tuple[int, int, int]:
    """(step, epoch, samples into the epoch) of the checkpoint, its state loaded."""
    state = read_checkpoint(ckpt_path, device)
    if "optimizer" not in state:
        raise ConfigError(
            f"{ckpt_path}: holds the weights alone (a packed run), so it cannot be "
            "resumed; start a new run from it with --init"
        )
    load_weights(model, state["model"], ckpt_path)
    try:
        opt.load_state_dict(state["optimizer"])
    except (KeyError, ValueError, RuntimeError) as exc:
        raise ConfigError(f"{ckpt_path}: optimizer state does not fit ({exc})") from None
    return int(state["step"]), int(state["epoch"]), int(state["samples_in_epoch"])


def write_config(out: Path, cfg: TrainConfig, mcfg: ModelConfig, data: TrainData) -> None:
    """The run's config.json: its settings (flat, by name), the model and the record config."""
    (out / "config.json").write_text(
        json.dumps(
            {
                "train": {**cfg.flat(), "data": _folders_json(cfg.data)},
                "model": asdict(mcfg),
                # The record config the inputs were built with: a driver that builds
                # records itself (score's closed loop) needs it, and with it here the
                # run folder is scored without its training shards on the disk.
                # In the goal mode trained (goal_view.py), which may not be the shards'.
                "record": _record_in_mode(dict(data.manifest.record_config), data.goal_mode),
            },
            default=str,
            indent=1,
        )
    )


def _check_finite(loss: torch.Tensor, model: torch.nn.Module, step: int, out: Path) -> None:
    """ConfigError when step ``step``'s loss or a gradient is not finite, before the step
    is applied: the run stops with its last checkpoint (a finite one) as it was, instead of
    training on and saving NaN weights."""
    bad = not bool(torch.isfinite(loss.detach()))
    if not bad:
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        bad = bool(grads) and not bool(torch.stack([torch.isfinite(g).all() for g in grads]).all())
    if bad:
        raise ConfigError(
            f"{out}: step {step}: the loss or its gradient is not finite (training diverged); "
            "the last checkpoint is kept: lower --lr, or resume from it"
        )


def _device(name: str) -> torch.device:
    """``auto``: CUDA when there is one, else the CPU; otherwise the device named (a
    ConfigError names one torch does not know or this machine does not have)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError) as exc:
        raise ConfigError(f"run.device: {name!r} is not a device ({exc})") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"run.device: {name!r}, but this machine has no CUDA device")
    if device.type == "cuda" and (device.index or 0) >= torch.cuda.device_count():
        raise ConfigError(f"run.device: {name!r}, but there are {torch.cuda.device_count()}")
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"run.device: {name!r}: training runs on cpu or cuda")
    return device


@dataclass
class _Fit:
    """A fit loop's state: the position in the run and the throughput so far."""

    step: int = 0
    epoch: int = 0
    skip: int = 0
    seen: int = 0
    start: float = 0.0

    def rate(self) -> float:
        return self.seen / max(time.perf_counter() - self.start, 1e-9)


@dataclass
class _Loop:
    """What the fit loop works with: the model (``net``: wrapped for data parallel),
    its optimiser, the loss inputs, where metrics go (None off rank 0) and how far to go.
    ``reader_only``: steps that compute the camera light reader and its loss alone."""

    cfg: TrainConfig
    data: TrainData
    losses: LossSetup
    model: NovaDrive
    net: torch.nn.Module
    opt: torch.optim.Optimizer
    device: torch.device
    metrics: object | None
    val_loader: DataLoader
    total_steps: int
    reader_only: bool
    rank: int = 0
    world: int = 1

    def one_step(self, cur: dict, prev: dict) -> tuple[torch.Tensor, dict[str, float]]:
        cuda = self.device.type == "cuda"
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=cuda):
            if self.reader_only:
                weight = self.losses.light_weight
                light = light_loss(self.model.light_head(cur["image"]), cur["light"], weight)
                return self.losses.weights.light * light, {"light": float(light.detach())}
            return self.losses.step_loss(self.net, cur, prev)

    def epoch_loader(self, fit: _Fit) -> DataLoader:
        """The batches of ``fit``'s epoch from where it stands (pairs: previous, current)."""
        sampler = _EpochSampler(
            len(self.data.indices), self.cfg.run.seed, fit.epoch, fit.skip, self.rank, self.world
        )
        return DataLoader(
            self.data.train,
            batch_size=self.cfg.optim.batch_size,
            sampler=[self.data.indices[i] for i in sampler],
            collate_fn=collate,
            num_workers=self.cfg.run.num_workers,
        )

    def after_step(self, fit: _Fit, row: dict, in_epoch: int) -> None:
        """Rank 0: the metrics line, the checkpoint and, when due, a validation."""
        if self.rank != 0:
            return
        self.metrics.write(json.dumps(row) + "\n")
        state = {"model": self.model.state_dict(), "optimizer": self.opt.state_dict()}
        position = {"step": fit.step, "epoch": fit.epoch, "samples_in_epoch": in_epoch}
        save_checkpoint({**state, **position}, Path(self.cfg.out) / "checkpoint.pt")
        if fit.step % self.cfg.run.val_every == 0:
            scores = self.losses.validate(self.model, self.val_loader, self.device)
            self.metrics.write(json.dumps({"step": fit.step, "epoch": fit.epoch, **scores}) + "\n")

    def run(self, fit: _Fit, progress: Callable[[dict], None] | None) -> None:
        """Optimiser steps from ``fit``'s position to ``total_steps``, epoch after epoch."""
        fit.start = time.perf_counter()
        while fit.step < self.total_steps:
            in_epoch = fit.skip
            for prev, cur in self.epoch_loader(fit):
                prev = to_device(prev, self.device)
                cur = self.losses.prepare(to_device(cur, self.device))
                loss, parts = self.one_step(cur, prev)
                for group in self.opt.param_groups:
                    group["lr"] = learning_rate(self.cfg, fit.step, self.total_steps)
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                _check_finite(loss, self.model, fit.step + 1, self.cfg.out)
                self.opt.step()
                fit.step += 1
                in_epoch += cur["action"].shape[0]
                fit.seen += cur["action"].shape[0]
                row = {
                    "step": fit.step,
                    "epoch": fit.epoch,
                    "loss": float(loss.detach()),
                    "lr": self.opt.param_groups[0]["lr"],
                    **parts,
                    "samples_per_s": fit.rate(),
                }
                self.after_step(fit, row, in_epoch)
                if progress is not None:
                    progress(dict(row, total_steps=self.total_steps))
                if fit.step >= self.total_steps:
                    return
            fit.epoch, fit.skip = fit.epoch + 1, 0


def train(cfg: TrainConfig, progress: Callable[[dict], None] | None = None) -> dict:
    """Train (or resume) a run in ``cfg.out``; returns the final summary (also summary.json)."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    world, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
    device = _device(cfg.run.device)
    if world > 1:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    torch.manual_seed(cfg.run.seed)
    if device.type == "cpu":
        torch.use_deterministic_algorithms(True)
    data = load_data(cfg)
    mcfg = build_model_config(cfg, data)
    losses = LossSetup(cfg, data, mcfg)
    model, added = build_model(cfg, mcfg, device)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.optim.lr)
    # A camera light reader trained alone (--train-added-only, the reader the one part
    # added): the policy is frozen and the reader sees the image alone, so the policy's
    # two forward passes a step (the frame, and the one before it for smoothness) cannot
    # change what it learns. Such steps compute the reader and its loss term alone, as
    # total_loss computes that term, and the weights come out the same (tested bit for
    # bit) in a fraction of the time; validation still runs the whole model.
    reader_only = (
        READER_ONLY_STEPS
        and world == 1
        and cfg.init.train_added_only
        and mcfg.light_from == "camera"
        and all(name.startswith("light_head.") for name in added)
    )
    fit = _Fit()
    if cfg.resume and (out / "checkpoint.pt").is_file():
        fit.step, fit.epoch, fit.skip = _resume(out / "checkpoint.pt", model, opt, device)
        _same_data(out, cfg)
    write_config(out, cfg, mcfg, data)
    per_epoch = math.ceil(len(data.indices) / world / cfg.optim.batch_size)
    loop = _Loop(
        cfg,
        data,
        losses,
        model,
        net=torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model,
        opt=opt,
        device=device,
        # Rank 0 alone writes the run's files.
        metrics=open_metrics(out / "metrics.jsonl", fit.step if cfg.resume else None)
        if rank == 0
        else None,
        val_loader=DataLoader(
            data.val,
            batch_size=cfg.optim.batch_size,
            collate_fn=collate,
            num_workers=cfg.run.num_workers,
        ),
        total_steps=cfg.run.steps if cfg.run.steps is not None else cfg.run.epochs * per_epoch,
        reader_only=reader_only,
        rank=rank,
        world=world,
    )
    loop.run(fit, progress)
    final = losses.validate(model, loop.val_loader, device)
    return write_summary(out, fit, final, data, losses, loop.metrics)


def write_summary(
    out: Path, fit: _Fit, final: dict, data: TrainData, losses: LossSetup, metrics
) -> dict:
    """The run's summary (returned; with ``metrics`` open, i.e. on rank 0, also written as
    summary.json, the last metrics line and loss.png)."""
    summary = {
        "steps": fit.step,
        "epochs_done": fit.epoch,
        "validated_on": data.val_note,
        **final,
        "model_val_action_mse": final.get("val_action_mse"),
        "constant_baseline_val_action_mse": final.get("val_baseline_action"),
        "samples_per_s": fit.rate(),
        "action_scale": [float(v) for v in losses.action_scale],
    }
    if data.light_labels is not None:
        summary["light_label_counts"] = data.light_labels.counts
    if metrics is not None:
        metrics.write(json.dumps({"step": fit.step, "final": True, **final}) + "\n")
        metrics.close()
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        from nova_data.drive.model.plots import loss_curve

        loss_curve(out / "metrics.jsonl", out / "loss.png")
    return summary
