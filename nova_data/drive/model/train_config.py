"""A training run's settings, grouped by concern, each declared once.

:class:`TrainConfig` holds where a run happens (``data``, ``out``, ``resume``) and five
sections of what it is: :class:`RunSettings`, :class:`OptimSettings`,
:class:`LossSettings`, :class:`ModelSettings` and :class:`InitSettings`. A section's
field carries its default, its help text and its bounds or choices
(:func:`nova_data.config.settings.setting`); from that one declaration come the check of the
value (here), the ``nova-data train`` option of the same name (``cli/train_cmd.py``) and
the recipe key ``[section] name`` (``recipe.py``). Setting names are unique across
sections, so a run's settings also read as one flat mapping (:meth:`TrainConfig.flat`,
the ``train`` object of a run's ``config.json``, unchanged since runs were first written).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from nova_data.config.check import check_declared, check_value
from nova_data.config.settings import CliForm, setting
from nova_data.drive.model.config import (
    ABLATIONS,
    LIGHT_SOURCES,
    LR_SCHEDULES,
    PRESETS,
    SPEED_SPACES,
    SPEED_TARGETS,
)
from nova_data.errors import ConfigError
from nova_data.features.goals import GOAL_MODES

__all__ = [
    "SECTIONS",
    "InitSettings",
    "LossSettings",
    "ModelSettings",
    "OptimSettings",
    "RunSettings",
    "TrainConfig",
    "setting_fields",
]


def _check_section(section: Any, name: str) -> None:
    """ConfigError naming ``name.field`` for a value of the wrong type, choice or range."""
    hints = typing.get_type_hints(type(section))
    for f in dataclasses.fields(section):
        value, key = getattr(section, f.name), f"{name}.{f.name}"
        if isinstance(value, str) and hints[f.name] == Path | None:
            value = Path(value)
            object.__setattr__(section, f.name, value)
        is_int = isinstance(value, int) and not isinstance(value, bool)
        if is_int and (hints[f.name] == float | None or hints[f.name] is float):
            value = float(value)
            object.__setattr__(section, f.name, value)
        if not isinstance(value, Path):
            check_value(value, hints[f.name], key)
    check_declared(section, f"{name}.")


class _Section:
    """Checks every field of a section dataclass when it is made."""

    def __post_init__(self) -> None:
        _check_section(self, next(k for k, v in SECTIONS.items() if v is type(self)))


@dataclass(frozen=True)
class RunSettings(_Section):
    preset: str = setting("tiny", "Model size (config.PRESETS).", choices=tuple(sorted(PRESETS)))
    epochs: int | None = setting(None, "Epochs [default: 10 unless --steps].", low=1)
    steps: int | None = setting(None, "Optimiser steps (instead of epochs).", low=1)
    seed: int = setting(0, "Seed of the weights and of every epoch's order.", low=0, high=2**63 - 1)
    val_every: int = setting(100, "Steps between validations (and one at the end).", low=1)
    device: str = setting("auto", "auto, cpu, cuda, cuda:1, ...")
    num_workers: int = setting(0, "DataLoader worker processes.", low=0)


@dataclass(frozen=True)
class OptimSettings(_Section):
    batch_size: int = setting(32, "Samples per optimiser step.", low=1)
    lr: float = setting(2e-4, "Adam's learning rate (the paper's 2e-4).", low=1e-12, high=1.0)
    lr_schedule: str = setting(
        "constant", "cosine: from --lr down to --lr / 20 at the last step.", choices=LR_SCHEDULES
    )


@dataclass(frozen=True)
class LossSettings(_Section):
    speed_loss: str = setting(
        "linear",
        "sqrt: compare speeds as sqrt(v + c), weighing errors near a stop more (docs/model.md).",
        choices=SPEED_SPACES,
    )
    speed_target: str = setting(
        "now",
        "next: train the speed on the expert's mean speed over the next 0.5 s (docs/model.md).",
        choices=SPEED_TARGETS,
    )
    balance_steer: float = setting(
        0.0,
        "Weight frames by inverse frequency of |steer| to this power (0 off, 1 balanced).",
        low=0.0,
        high=1.0,
    )
    balance_start: float = setting(
        0.0,
        "With --ego-history: weight pulling away against waiting at each stop length to "
        "this power (0 off, 1 balanced; docs/model.md).",
        low=0.0,
        high=1.0,
    )
    future_loss: float = setting(
        0.0,
        "Weight of an auxiliary loss on a head that predicts the expert's future path "
        "(the records' future steps; 0: no such head; docs/model.md).",
        low=0.0,
    )
    light_loss: float = setting(
        0.0,
        "Weight of an auxiliary loss on a head that names the light ahead (none, green, "
        "yellow, red) from the records' light_ahead column (synthetic-town shards; 0: no "
        "such head; docs/model.md).",
        low=0.0,
    )


@dataclass(frozen=True)
class ModelSettings(_Section):
    ablation: str | None = setting(None, "A Table II ablation.", choices=ABLATIONS)
    ego_history: bool = setting(
        False, "Give the model how long it has stood still, from past_speed_mps (docs/model.md)."
    )
    ego_min_stop_steps: int = setting(
        1,
        "With --ego-history: past steps (0.5 s each) a stop lasts before the token shows it.",
        low=1,
    )
    goal_skip: bool = setting(
        False,
        "Add an MLP of the goal waypoint's values to the action head's output (docs/model.md).",
    )
    colour_pool: bool = setting(
        False, "Add max-pooled conv features of the camera to the action token (docs/model.md)."
    )
    light_from: str = setting(
        "act",
        "What the light head reads: the action token, or the camera alone (a reader apart "
        "from the policy; docs/model.md).",
        choices=LIGHT_SOURCES,
    )
    goal_mode: str | None = setting(
        None,
        "The goal prompt's form to train on, written from the records' goal columns "
        "[default: the mode the shards were built in] (docs/goal-prompt.md).",
        choices=GOAL_MODES,
    )


@dataclass(frozen=True)
class InitSettings(_Section):
    init: Path | None = setting(
        None,
        "Start from this checkpoint's weights (e.g. fine-tune the top layers).",
        cli=CliForm(path="file"),
    )
    train_added_only: bool = setting(
        False,
        "With --init: train only the parts this run adds (a head, the pool); the init "
        "run's weights, and so its driving, stay as they were.",
    )


# Recipe section -> its settings; also the TrainConfig attribute that holds it.
SECTIONS: dict[str, type] = {
    "run": RunSettings,
    "optim": OptimSettings,
    "loss": LossSettings,
    "model": ModelSettings,
    "init": InitSettings,
}


def setting_fields() -> dict[str, tuple[str, dataclasses.Field, Any]]:
    """Every setting: name -> (its section, its field, its type hint)."""
    out = {}
    for section, cls in SECTIONS.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            out[f.name] = (section, f, hints[f.name])
    return out


@dataclass(frozen=True)
class TrainConfig:
    """One training run. ``data``: a dataset folder or URI, or several built with the same
    record settings (trained on as one; remote shards are cached in remote_cache());
    ``out``: the run folder; ``resume``: continue its last checkpoint."""

    data: Path | str | tuple[Path | str, ...]
    out: Path
    resume: bool = False
    run: RunSettings = field(default_factory=RunSettings)
    optim: OptimSettings = field(default_factory=OptimSettings)
    loss: LossSettings = field(default_factory=LossSettings)
    model: ModelSettings = field(default_factory=ModelSettings)
    init: InitSettings = field(default_factory=InitSettings)

    def __post_init__(self) -> None:
        model, loss = self.model, self.loss
        if model.ego_min_stop_steps != 1 and not model.ego_history:
            raise ConfigError("ego_min_stop_steps: only means something with ego_history")
        if loss.balance_start and not model.ego_history:
            # The bins are the stop lengths the ego-history token shows.
            raise ConfigError("balance_start: only means something with ego_history")
        if self.init.train_added_only and self.init.init is None:
            raise ConfigError("train_added_only: needs init (the run whose weights stay)")
        if self.run.epochs is None and self.run.steps is None:
            object.__setattr__(self, "run", dataclasses.replace(self.run, epochs=10))

    @classmethod
    def of(
        cls, data: Path | str | tuple[Path | str, ...], out: Path | str, **settings: Any
    ) -> TrainConfig:
        """A config from flat settings (``lr=1e-3, steps=10``; ``resume`` too), each put in
        its section; an unknown name is a ConfigError."""
        resume = settings.pop("resume", False)
        fields = setting_fields()
        grouped: dict[str, dict[str, Any]] = {name: {} for name in SECTIONS}
        for name, value in settings.items():
            if name not in fields:
                raise ConfigError(f"{name}: not a training setting")
            grouped[fields[name][0]][name] = value
        sections = {name: SECTIONS[name](**values) for name, values in grouped.items()}
        return cls(data=data, out=Path(out), resume=resume, **sections)

    def flat(self) -> dict[str, Any]:
        """Every setting by name, with data, out and resume (a run's config.json ``train``)."""
        out: dict[str, Any] = {"data": self.data, "out": self.out, "resume": self.resume}
        for name in SECTIONS:
            out.update(dataclasses.asdict(getattr(self, name)))
        return out
