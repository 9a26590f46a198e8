"""Inference: load a trained run and get steering, speed, rationale and the safety flag."""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch

from nova_data.config.check import check_config
from nova_data.drive.model.config import LIGHT_CLASSES, ModelConfig
from nova_data.drive.model.novadrive import NovaDrive
from nova_data.drive.model.run_files import load_weights, read_checkpoint
from nova_data.drive.model.safety import safety_check
from nova_data.errors import ConfigError
from nova_data.features.context import RationaleTokenizer
from nova_data.reading.dataset import collate

__all__ = ["Policy"]


def run_model_config(run: Path) -> ModelConfig:
    """The ModelConfig of a run folder's config.json; ConfigError names the file and what
    is wrong (not JSON, no model settings, a setting of the wrong type or value)."""
    path = Path(run) / "config.json"
    try:
        raw = json.loads(path.read_text())["model"]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: not a run's config ({type(exc).__name__}: {exc})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: its model settings are not an object")
    raw = {"goal_value_code": False, "area_resample": False, **raw}  # runs from before them
    names = {f.name for f in fields(ModelConfig)}
    values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in raw.items() if k in names}
    try:
        cfg = ModelConfig(**values)
        check_config(cfg, "model.")
    except (ConfigError, TypeError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return cfg


class Policy:
    """A trained NovaDrive. ``brake_override``: the safety monitor sets speed 0 when flagged."""

    def __init__(
        self, model: NovaDrive, *, brake_override: bool = False, map_radius_m: float = 25.0
    ) -> None:
        self.model = model.eval()
        self.brake_override = brake_override
        self.radius = map_radius_m
        self.words = RationaleTokenizer(model.cfg.rationale_k)

    @classmethod
    def load(cls, run: Path, *, device: str = "cpu", **kwargs) -> Policy:
        """From a run folder (config.json + checkpoint.pt) written by ``nova-data train``."""
        run = Path(run)
        if not (run / "config.json").is_file() or not (run / "checkpoint.pt").is_file():
            raise ConfigError(f"{run}: not a training run (needs config.json and checkpoint.pt)")
        cfg = run_model_config(run)
        try:
            model = NovaDrive(cfg)
        except (RuntimeError, ValueError, TypeError, AssertionError) as exc:
            raise ConfigError(
                f"{run / 'config.json'}: its model settings do not make a model ({exc})"
            ) from None
        state = read_checkpoint(run / "checkpoint.pt", device)
        load_weights(model, state["model"], run / "checkpoint.pt")
        bad = [
            name
            for name, p in model.state_dict().items()
            if p.is_floating_point() and not torch.isfinite(p).all()
        ]
        if bad:
            raise ConfigError(
                f"{run / 'checkpoint.pt'}: weights that are not finite ({', '.join(bad[:4])}"
                f"{' ...' if len(bad) > 4 else ''}): a diverged run"
            )
        return cls(model.to(device), **kwargs)

    @torch.no_grad()
    def predict(self, batch: dict[str, Any] | list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Per sample: steer_rad, speed_mps, rationale (text), unsafe (safety flag), and
        with a future head (``train --future-loss``) future_xy_m: (T, 2) float32 numpy, the
        predicted path's (x, y) m in the ego frame at each future step; with a light head
        (``train --light-loss``) light: the class it names (LIGHT_CLASSES) and light_probs:
        {class: probability}. Neither changes what drives."""
        if isinstance(batch, list):
            batch = collate(batch)
        elif batch["goal_ids"].dim() == 1:  # one sample from ShardDataset
            batch = collate([batch])
        device = next(self.model.parameters()).device
        batch = {k: (v.to(device) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
        out = self.model(batch)
        action = out["action"]
        cfg = self.model.cfg
        unsafe = safety_check(
            action,
            batch["occupancy"],
            batch["map"][:, 0],
            cfg.v_max_mps,
            cfg.wheelbase_m,
            self.radius,
        )
        ids = out["rationale_logits"].argmax(-1)
        results = []
        for i in range(action.shape[0]):
            speed = float(action[i, 1].clamp(0, 1)) * cfg.v_max_mps
            if self.brake_override and bool(unsafe[i]):
                speed = 0.0
            row = {
                "steer_rad": float(action[i, 0]),
                "speed_mps": speed,
                "rationale": self.words.decode(ids[i].tolist()),
                "unsafe": bool(unsafe[i]),
            }
            if "future" in out:
                row["future_xy_m"] = out["future"][i].float().cpu().numpy()
            if "light_logits" in out:
                probs = out["light_logits"][i].float().softmax(0).tolist()
                row["light_probs"] = dict(zip(LIGHT_CLASSES, probs))
                row["light"] = LIGHT_CLASSES[max(range(len(probs)), key=probs.__getitem__)]
            results.append(row)
        return results
