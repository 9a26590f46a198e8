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

from nova_data.dataset import ShardDataset, collate, remote_cache, to_tensors
from nova_data.drive.model.balance import StartBalance, SteerBalance
from nova_data.drive.model.config import (
    LIGHT_CLASSES,
    LIGHT_SOURCES,
    LR_SCHEDULES,
    PRESETS,
    SPEED_SPACES,
    SPEED_TARGETS,
    ModelConfig,
    apply_ablation,
)
from nova_data.drive.model.light_labels import FolderTagged, LightLabels, inverse_sqrt_class_weights
from nova_data.drive.model.losses import (
    LossWeights,
    coded_actions,
    light_loss,
    target_actions,
    total_loss,
)
from nova_data.drive.model.novadrive import NovaDrive
from nova_data.drive.model.run_files import (
    load_init_weights,
    load_weights,
    open_metrics,
    read_checkpoint,
    save_checkpoint,
)
from nova_data.drive.model.validation import evaluate, to_device
from nova_data.errors import ConfigError, ShardError
from nova_data.features.goals import GOAL_MODES, GoalTokenizer
from nova_data.goal_view import GoalView, shards_goal_mode

__all__ = ["TrainConfig", "learning_rate", "model_config_for", "train"]


@dataclass(frozen=True)
class TrainConfig:
    # A dataset folder or URI, or several built with the same record settings (trained on as
    # one); remote shards are cached in remote_cache() (downloaded once, checked).
    data: Path | str | tuple[Path | str, ...]
    out: Path
    preset: str = "tiny"
    epochs: int | None = None
    steps: int | None = None
    batch_size: int = 32
    lr: float = 2e-4
    ablation: str | None = None
    device: str = "auto"
    resume: bool = False
    init: Path | None = None
    seed: int = 0
    num_workers: int = 0
    val_every: int = 100  # steps between validations (and at the end)
    balance_steer: float = 0.0  # power of the steering-balanced loss weights (model/balance.py)
    balance_start: float = 0.0  # power of the start-balanced loss weights (model/balance.py)
    lr_schedule: str = "constant"  # constant | cosine (to lr / 20 at the last step)
    speed_loss: str = "linear"  # linear | sqrt: the space the speed's MSE is taken in (losses.py)
    ego_history: bool = False  # the model's ego-history token (encoders.EgoHistory)
    ego_min_stop_steps: int = 1  # past steps a stop lasts before that token shows it
    speed_target: str = "now"  # now | next: the speed trained towards (losses.target_actions)
    goal_skip: bool = False  # an MLP path from the goal values to the action (encoders.GoalSkip)
    future_loss: float = 0.0  # weight of the future-path head's loss (0: no head; losses.py)
    colour_pool: bool = False  # max-pooled camera features into <act> (model/colour_pool.py)
    light_loss: float = 0.0  # weight of the light head's loss (0: no head; light_labels.py)
    light_from: str = "act"  # act | camera: what the light head reads (model/light_reader.py)
    train_added_only: bool = False  # with init: train only the parts the init run lacks
    goal_mode: str | None = None  # the goal prompt's form (GOAL_MODES); None: the shards'

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ConfigError(f"preset: {self.preset!r} is not one of {sorted(PRESETS)}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"lr_schedule: {self.lr_schedule!r} is not one of {LR_SCHEDULES}")
        if self.speed_loss not in SPEED_SPACES:
            raise ConfigError(f"speed_loss: {self.speed_loss!r} is not one of {SPEED_SPACES}")
        if self.speed_target not in SPEED_TARGETS:
            raise ConfigError(f"speed_target: {self.speed_target!r} is not one of {SPEED_TARGETS}")
        if self.ego_min_stop_steps != 1 and not self.ego_history:
            raise ConfigError("ego_min_stop_steps: only means something with ego_history")
        if self.balance_start and not self.ego_history:
            # The bins are the stop lengths the ego-history token shows.
            raise ConfigError("balance_start: only means something with ego_history")
        if self.light_loss < 0:
            raise ConfigError("light_loss: must be >= 0")
        if self.light_from not in LIGHT_SOURCES:
            raise ConfigError(f"light_from: {self.light_from!r} is not one of {LIGHT_SOURCES}")
        if self.goal_mode is not None and self.goal_mode not in GOAL_MODES:
            raise ConfigError(f"goal_mode: {self.goal_mode!r} is not one of {GOAL_MODES}")
        if self.train_added_only and self.init is None:
            raise ConfigError("train_added_only: needs init (the run whose weights stay)")
        if self.epochs is None and self.steps is None:
            object.__setattr__(self, "epochs", 10)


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
    if cfg.lr_schedule == "constant" or total_steps <= 1:
        return cfg.lr
    floor = cfg.lr / 20.0
    progress = min(step / (total_steps - 1), 1.0)
    return floor + (cfg.lr - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))


def model_config_for(
    preset: str,
    manifest: dict,
    ablation: str | None,
    *,
    ego_history: bool = False,
    ego_min_stop_steps: int = 1,
    goal_skip: bool = False,
    future_head: bool = False,
    colour_pool: bool = False,
    light_head: bool = False,
    light_from: str = "act",
    goal_mode: str | None = None,
) -> ModelConfig:
    """The preset sized to the shards' dimensions (from their manifest), its goal
    vocabulary that of ``goal_mode``'s built-in tokenizer (None: the shards' mode)."""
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
        future_head=future_head,
        colour_pool=colour_pool,
        light_head=light_head,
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


def train(cfg: TrainConfig, progress: Callable[[dict], None] | None = None) -> dict:
    """Train (or resume) a run in ``cfg.out``; returns the final summary (also summary.json)."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    world, rank = int(os.environ.get("WORLD_SIZE", "1")), int(os.environ.get("RANK", "0"))
    device = torch.device(
        "cuda"
        if cfg.device == "auto" and torch.cuda.is_available()
        else ("cpu" if cfg.device == "auto" else cfg.device)
    )
    if world > 1:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
    torch.manual_seed(cfg.seed)
    if device.type == "cpu":
        torch.use_deterministic_algorithms(True)
    train_ds = ShardDataset(cfg.data, split="train", pairs=True, cache_dir=remote_cache(cfg.data))
    manifest = train_ds.shards.manifest
    goal_mode = cfg.goal_mode or shards_goal_mode(manifest)
    # Another goal mode than the shards': prompts and ids written again from the records'
    # goal columns (goal_view.py).
    view = (
        None
        if goal_mode == shards_goal_mode(manifest)
        else GoalView(goal_mode, goal_k=manifest.dims["goal_k"])
    )
    if view is not None:
        train_ds = ShardDataset(
            cfg.data, split="train", pairs=True, transform=view, cache_dir=remote_cache(cfg.data)
        )
    mcfg = model_config_for(
        cfg.preset,
        manifest,
        cfg.ablation,
        ego_history=cfg.ego_history,
        ego_min_stop_steps=cfg.ego_min_stop_steps,
        goal_skip=cfg.goal_skip,
        future_head=cfg.future_loss > 0,
        colour_pool=cfg.colour_pool,
        light_head=cfg.light_loss > 0,
        light_from=cfg.light_from,
        goal_mode=goal_mode,
    )
    weights = LossWeights(
        smoothness=0.0 if cfg.ablation == "no-smoothness" else 0.1,
        future=cfg.future_loss,
        light=cfg.light_loss,
    )
    # The town's light state ahead of every record (model/light_labels.py), train and val.
    light_labels = LightLabels(train_ds.shards.roots) if cfg.light_loss else None
    indices = (
        _subset_fraction(train_ds, 0.25)
        if cfg.ablation == "data-fraction-0.25"
        else list(range(len(train_ds)))
    )
    try:
        val_ds = ShardDataset(
            cfg.data,
            split="val",
            pairs=True,
            transform=view or to_tensors,
            cache_dir=remote_cache(cfg.data),
        )
        val_note = "val split"
    except ShardError:  # no val shards: validate on train, and say so in the summary
        val_ds, val_note = train_ds, "train split (the dataset has no val split)"
    if light_labels is not None:  # each batch says which folder its records are from
        train_ds, val_ds = FolderTagged(train_ds), FolderTagged(val_ds)
    # What the action loss trains towards (losses.target_actions); the future step is the
    # record config's, from the manifest.
    step_s = manifest.future_step_s

    def retarget(batch: dict) -> dict:
        action = target_actions(
            batch["action"],
            batch["future"],
            batch["future_valid"],
            cfg.speed_target,
            step_s=step_s,
            v_max_mps=mcfg.v_max_mps,
        )
        return {**batch, "action": action}

    def prepare(batch: dict) -> dict:
        """A loader's batch as the loss takes it: retargeted, with its light labels."""
        if light_labels is not None:
            batch = {**batch, "light": light_labels(batch["record_id"], batch["folder"])}
        return retarget(batch)

    # The constant baseline predicts the mean training target; read just those columns.
    cols = ShardDataset(
        cfg.data,
        split="train",
        columns=["steer_rad", "speed_norm", "future_xyyaw", "future_valid"]
        + (["past_speed_mps"] if cfg.balance_start else []),
        transform=None,
        cache_dir=remote_cache(cfg.data),
    )
    rows = [cols[i] for i in indices]
    actions = retarget(
        {
            "action": torch.tensor([[float(r["steer_rad"]), float(r["speed_norm"])] for r in rows]),
            "future": torch.from_numpy(np.stack([r["future_xyyaw"] for r in rows])),
            "future_valid": torch.from_numpy(np.stack([r["future_valid"] for r in rows])),
        }
    )["action"]
    baseline = actions.mean(0)
    light_weight = None
    if light_labels is not None:
        light_weight = inverse_sqrt_class_weights(
            light_labels([r["record_id"] for r in rows], [cols.folder_of(i) for i in indices]),
            len(LIGHT_CLASSES),
        )
    # Per-dimension standardisation of the action loss (losses.py says why), in the space
    # the loss compares the speed in.
    coded = coded_actions(actions, cfg.speed_loss)
    action_scale = coded.std(0).clamp_min(1e-3) if len(actions) > 1 else torch.ones(2)
    steer_balance = (
        SteerBalance(actions[:, 0].numpy(), cfg.balance_steer) if cfg.balance_steer else None
    )
    start_balance = (
        StartBalance(
            np.stack([r["past_speed_mps"] for r in rows]),
            actions[:, 1].numpy() * mcfg.v_max_mps,
            cfg.balance_start,
            min_stop_steps=cfg.ego_min_stop_steps,
        )
        if cfg.balance_start
        else None
    )

    def sample_weight(batch: dict) -> torch.Tensor | None:
        """The frames' loss weights (model/balance.py), None when unweighted."""
        w = None
        if steer_balance is not None:
            w = steer_balance(batch["action"][:, 0])
        if start_balance is not None:
            ws = start_balance(batch["past_speed"], batch["action"][:, 1] * mcfg.v_max_mps)
            w = ws if w is None else w * ws
        return w

    model = NovaDrive(mcfg).to(device)
    added: set[str] = set()
    if cfg.init is not None:
        added = load_init_weights(model, cfg.init, device)
        if cfg.train_added_only:
            if not added:
                raise ConfigError(
                    f"train_added_only: this run adds nothing to {cfg.init} (add a part: "
                    "--future-loss, --colour-pool or --light-loss)"
                )
            for name, p in model.named_parameters():
                p.requires_grad_(name in added)
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.lr)
    # A camera light reader trained alone (--train-added-only, the reader the one part
    # added): the policy is frozen and the reader sees the image alone, so the policy's
    # two forward passes a step (the frame, and the one before it for smoothness) cannot
    # change what it learns. Such steps compute the reader and its loss term alone, as
    # total_loss computes that term, and the weights come out the same (tested bit for
    # bit) in a fraction of the time; validation still runs the whole model.
    reader_only = (
        READER_ONLY_STEPS
        and world == 1
        and cfg.train_added_only
        and mcfg.light_from == "camera"
        and all(name.startswith("light_head.") for name in added)
    )
    ckpt_path = out / "checkpoint.pt"
    step, epoch, skip = 0, 0, 0
    if cfg.resume and ckpt_path.is_file():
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
        step, epoch, skip = int(state["step"]), int(state["epoch"]), int(state["samples_in_epoch"])
    ddp = torch.nn.parallel.DistributedDataParallel(model) if world > 1 else model
    (out / "config.json").write_text(
        json.dumps(
            {
                "train": {**asdict(cfg), "data": _folders_json(cfg.data)},
                "model": asdict(mcfg),
                # The record config the inputs were built with: a driver that builds
                # records itself (score's closed loop) needs it, and with it here the
                # run folder is scored without its training shards on the disk.
                # In the goal mode trained (goal_view.py), which may not be the shards'.
                "record": _record_in_mode(dict(manifest.record_config), goal_mode),
            },
            default=str,
            indent=1,
        )
    )
    per_epoch = math.ceil(len(indices) / world / cfg.batch_size)
    total_steps = cfg.steps if cfg.steps is not None else cfg.epochs * per_epoch
    # Rank 0 alone writes the run's files.
    metrics = (
        open_metrics(out / "metrics.jsonl", step if cfg.resume else None) if rank == 0 else None
    )
    val_loader = DataLoader(
        val_ds, batch_size=cfg.batch_size, collate_fn=collate, num_workers=cfg.num_workers
    )

    def validate() -> dict[str, float]:
        return evaluate(
            model,
            val_loader,
            device,
            weights,
            baseline,
            action_scale,
            cfg.speed_loss,
            prepare,
            light_weight,
        )

    def step_loss(cur: dict, prev: dict) -> tuple[torch.Tensor, dict[str, float]]:
        """The training loss of a batch and its parts (losses.total_loss)."""
        out_cur = ddp(cur)
        with torch.no_grad():
            out_prev = ddp(prev) if weights.smoothness else None
        return total_loss(
            out_cur,
            cur,
            weights,
            prev_out=out_prev,
            v_max_mps=mcfg.v_max_mps,
            wheelbase_m=mcfg.wheelbase_m,
            action_scale=action_scale,
            sample_weight=sample_weight(cur),
            speed_space=cfg.speed_loss,
            light_weight=light_weight,
        )

    start, seen = time.perf_counter(), 0
    while step < total_steps:
        sampler = _EpochSampler(len(indices), cfg.seed, epoch, skip, rank, world)
        loader = DataLoader(
            train_ds,
            batch_size=cfg.batch_size,
            sampler=[indices[i] for i in sampler],
            collate_fn=collate,
            num_workers=cfg.num_workers,
        )
        in_epoch = skip
        for prev, cur in loader:
            prev, cur = to_device(prev, device), prepare(to_device(cur, device))
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=device.type == "cuda"):
                if reader_only:
                    light = light_loss(model.light_head(cur["image"]), cur["light"], light_weight)
                    loss, parts = weights.light * light, {"light": float(light.detach())}
                else:
                    loss, parts = step_loss(cur, prev)
            for group in opt.param_groups:
                group["lr"] = learning_rate(cfg, step, total_steps)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            in_epoch += cur["action"].shape[0]
            seen += cur["action"].shape[0]
            row = {
                "step": step,
                "epoch": epoch,
                "loss": float(loss.detach()),
                "lr": opt.param_groups[0]["lr"],
                **parts,
                "samples_per_s": seen / max(time.perf_counter() - start, 1e-9),
            }
            if rank == 0:
                metrics.write(json.dumps(row) + "\n")
                save_checkpoint(
                    {
                        "model": model.state_dict(),
                        "optimizer": opt.state_dict(),
                        "step": step,
                        "epoch": epoch,
                        "samples_in_epoch": in_epoch,
                    },
                    ckpt_path,
                )
            if rank == 0 and step % cfg.val_every == 0:
                metrics.write(json.dumps({"step": step, "epoch": epoch, **validate()}) + "\n")
            if progress is not None:
                progress(dict(row, total_steps=total_steps))
            if step >= total_steps:
                break
        else:
            epoch, skip = epoch + 1, 0
            continue
        break
    final = validate()
    summary = {
        "steps": step,
        "epochs_done": epoch,
        "validated_on": val_note,
        **final,
        "model_val_action_mse": final.get("val_action_mse"),
        "constant_baseline_val_action_mse": final.get("val_baseline_action"),
        "samples_per_s": seen / max(time.perf_counter() - start, 1e-9),
        "action_scale": [float(v) for v in action_scale],
    }
    if light_labels is not None:
        summary["light_label_counts"] = light_labels.counts
    if rank == 0:
        metrics.write(json.dumps({"step": step, "final": True, **final}) + "\n")
        metrics.close()
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        from nova_data.drive.model.plots import loss_curve

        loss_curve(out / "metrics.jsonl", out / "loss.png")
    return summary
