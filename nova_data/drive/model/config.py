"""Model configuration and presets (tiny, small, paper) and the paper's Table II ablations."""

from __future__ import annotations

from dataclasses import dataclass, replace

from nova_data.contract import LIGHT_STATES
from nova_data.errors import ConfigError

__all__ = [
    "ABLATIONS",
    "EGO_STOPPED_MPS",
    "FUTURE_UNIT_M",
    "LIGHT_CLASSES",
    "LIGHT_SOURCES",
    "LR_SCHEDULES",
    "PRESETS",
    "SPEED_SPACES",
    "SPEED_TARGETS",
    "VARIANTS",
    "ModelConfig",
    "apply_ablation",
]

# Below this speed (m/s) a past step counts as stopped for the ego-history token: the
# closed loop's stop-sign rule (scoring) uses the same 0.3 m/s.
EGO_STOPPED_MPS = 0.3

# The future head's outputs are in units of 10 m: a 4 s path at town speeds spans ~0-45 m,
# so the raw outputs stay within a few units, like the standardised action.
FUTURE_UNIT_M = 10.0

# The light head's classes (light_labels.py): no signalled stop line within 45 m ahead,
# or the colour of the one the ego drives towards.
LIGHT_CLASSES = LIGHT_STATES  # the values of the records' light_ahead

# What the light head reads (ModelConfig.light_from): the action token, or the camera
# alone (light_reader.py).
LIGHT_SOURCES = ("act", "camera")

# Training choices, here (torch-free) so the CLI offers the same names train.py checks.
LR_SCHEDULES = ("constant", "cosine")  # train.learning_rate
SPEED_SPACES = ("linear", "sqrt")  # losses.speed_code
SPEED_TARGETS = ("now", "next")  # losses.target_actions


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of every component. ``image_size`` / ``map_size``: encoder inputs (px)."""

    d_model: int = 64
    heads: int = 4
    image_size: int = 64
    vit_layers: int = 2
    map_size: int = 64
    map_layers: int = 8
    swin_dims: tuple[int, ...] = (16, 32)
    swin_depths: tuple[int, ...] = (2, 2)
    swin_window: int = 4
    map_grid: int = 8
    depth_grid: int = 16
    goal_k: int = 8
    goal_vocab: int = 847
    goal_value_code: bool = True  # smooth code of the built-in vocabulary's bin values
    backbone_layers: int = 2
    trainable_top: int = 2  # top backbone layers that train; the rest are frozen
    rationale_k: int = 16
    rationale_vocab: int = 122
    fusion: str = "cross"  # cross | concat
    use_goal: bool = True
    use_map: bool = True
    coarse_map: bool = False  # map resampled to 0.4 m/px (125 px) and back (nearest)
    # A direct MLP path from the goal tokens' value codes to the action (encoders.GoalSkip).
    goal_skip: bool = False
    ego_history: bool = False  # an ego token: how long it has stood still (past_speed_mps)
    # Shrink inputs by area (map bit-planes averaged per block, camera antialiased) rather
    # than by point sampling, which keeps ~40 % of a 0.4 m line's blocks at 64 px (encoders).
    area_resample: bool = True
    past_steps: int = 10
    # The ego token shows a stop once it has lasted this many past steps (1: from the first
    # past step below EGO_STOPPED_MPS); before that the stop looks like driving to it.
    ego_min_stop_steps: int = 1
    # A head that predicts the expert's future path (future_xyyaw's x, y) from the <act>
    # token, trained as an auxiliary loss (heads.future_loss); future_steps: its length.
    future_head: bool = False
    future_steps: int = 8
    # Max-pooled conv features of the camera added to the <act> token (colour_pool.py).
    colour_pool: bool = False
    # A head that classifies the light ahead (light_labels.LIGHT_CLASSES), trained as an
    # auxiliary loss (heads.light_loss) on the town's light states. light_from: what it
    # reads, "act" (a linear layer on <act>) or "camera" (light_reader.py: the camera
    # alone, apart from the policy).
    light_head: bool = False
    light_from: str = "act"
    wheelbase_m: float = 2.588
    v_max_mps: float = 15.0

    def __post_init__(self) -> None:
        if self.goal_skip and not self.goal_value_code:
            raise ConfigError("goal_skip: needs goal_value_code (the goal values it reads)")
        if self.fusion not in ("cross", "concat"):
            raise ConfigError(f"fusion: {self.fusion!r} is not cross or concat")
        if not 1 <= self.ego_min_stop_steps <= self.past_steps:
            raise ConfigError("ego_min_stop_steps: must be between 1 and past_steps")
        if not 0 <= self.trainable_top <= self.backbone_layers:
            raise ConfigError("trainable_top: must be between 0 and backbone_layers")
        if self.light_from not in LIGHT_SOURCES:
            raise ConfigError(f"light_from: {self.light_from!r} is not one of {LIGHT_SOURCES}")


PRESETS = {
    "tiny": ModelConfig(),
    "small": ModelConfig(
        d_model=256,
        heads=8,
        image_size=224,
        vit_layers=6,
        map_size=256,
        swin_dims=(48, 96, 192, 384),
        swin_depths=(2, 2, 2, 2),
        swin_window=8,
        backbone_layers=6,
        trainable_top=6,
    ),
    # The paper: ViT-H/14 (32 layers, 1280 wide, 16 heads; 224 px -> the 16x16 grid),
    # Swin-T (patch 4, window 7, 96-192-384-768, depths 2-2-6-2) to an 8x8 grid, d = 1024,
    # an 11B-class backbone stood in for by 40 layers of width 1024 with the top 15 trainable.
    "paper": ModelConfig(
        d_model=1024,
        heads=16,
        image_size=224,
        vit_layers=32,
        map_size=256,
        swin_dims=(96, 192, 384, 768),
        swin_depths=(2, 2, 6, 2),
        swin_window=7,
        backbone_layers=40,
        trainable_top=15,
    ),
}

ABLATIONS = (
    "no-goal-tokens",
    "no-map-tokens",
    "concat-fusion",
    "frozen-backbone",
    "coarse-map",
    "data-fraction-0.25",
    "no-smoothness",
)
# Table II rows: the full model (no ablation) first, the reference of every delta.
VARIANTS = ("full", *ABLATIONS)


def apply_ablation(cfg: ModelConfig, name: str | None) -> ModelConfig:
    """The model side of an ablation (data fraction and smoothness live in training)."""
    if name in (None, "", "data-fraction-0.25", "no-smoothness"):
        return cfg
    changes = {
        "no-goal-tokens": {"use_goal": False},
        "no-map-tokens": {"use_map": False},
        "concat-fusion": {"fusion": "concat"},
        "frozen-backbone": {"trainable_top": 0},
        "coarse-map": {"coarse_map": True},
    }
    if name not in changes:
        raise ConfigError(f"ablation: {name!r} is not one of {ABLATIONS}")
    return replace(cfg, **changes[name])
