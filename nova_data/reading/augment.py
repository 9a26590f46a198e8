"""Seeded train-time augmentation of decoded records, consistent across modalities.

``Augment(AugmentConfig(flip_p=0.5, brightness=0.2, ...), goal_k=8, rationale_k=16)`` is
a dataset transform: ``ShardDataset(root, transform=aug)`` (it reads the columns
:meth:`Augment.columns` names). Each record's draws come from (seed, epoch, record id),
so they are the same in any worker and on any rank, and change with :meth:`set_epoch`.

* Photometric, on the camera only: brightness and contrast (factors in [1 - a, 1 + a]),
  saturation (the same), hue (a shift in [-h, h] degrees), JPEG re-compression at a
  quality drawn from ``jpeg_quality`` (encoded and decoded once).
* Horizontal flip, the whole scene mirrored across the ego's heading line (y -> -y in
  the ego frame): the camera image and the depth (image, mask, tokens, coverage) flipped
  left-right with their intrinsics (cx -> W - 1 - cx); the map raster and the occupancy
  mirrored exactly (column c takes column N - 2 - c: the ego's pixel is not the grid's
  centre, so a plain reversal would shift the scene half a pixel; the last column has no
  source and is empty); agents, the future trajectory and the action with y, yaw, vy and
  steering negated; the goal reflected across the heading line (east / north) with its
  yaw negated, its prompt and token ids written again; "left" and "right" swapped in the
  rationale and its ids. The camera is taken to look along the ego's x axis (as
  CAM_FRONT and Waymo FRONT do within a degree or two); the world position of the ego
  and the episode goal pose are left as they were.
"""

from __future__ import annotations

import functools
import math
import re
import zlib
from dataclasses import dataclass, fields
from typing import Any

import cv2
import numpy as np

from nova_data.errors import ConfigError
from nova_data.features.context import RationaleTokenizer
from nova_data.features.goals import GOAL_COLUMNS, GoalTokenizer, render_goal

__all__ = ["Augment", "AugmentConfig", "mirror_record"]

# What a flip or a camera transform needs beyond what the model reads.
_FLIP_COLUMNS = ("ego_pose", *GOAL_COLUMNS, "rationale")
# Each mirrored goal value: (column, {value: its mirror}); the others map to themselves.
_MIRRORED_VALUES = (
    ("goal_command", {0: 1, 1: 0}),  # turn right <-> turn left
    ("goal_intent", {2: 3, 3: 2}),  # GO_LEFT <-> GO_RIGHT
    ("goal_route_turn", {1: 2, 2: 1}),  # left <-> right
)
_MODE_COLUMNS = {
    "waypoint": ("goal_east_m", "goal_north_m", "goal_yaw_deg"),
    "command": ("goal_command",),
    "intent": ("goal_intent",),
    "route_text": ("goal_route_turn", "goal_route_distance_m"),
}


@dataclass(frozen=True)
class AugmentConfig:
    """``flip_p``: probability of the mirror; ``brightness`` / ``contrast`` /
    ``saturation``: largest relative change; ``hue_deg``: largest hue shift;
    ``jpeg_quality``: (low, high) of a re-compression quality, None: none."""

    flip_p: float = 0.0
    brightness: float = 0.0
    contrast: float = 0.0
    saturation: float = 0.0
    hue_deg: float = 0.0
    jpeg_quality: tuple[int, int] | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("jpeg_quality", "seed"):
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ConfigError(f"augment.{f.name}: {value!r} is not a number >= 0")
        if not self.flip_p <= 1 or not self.brightness < 1 or not self.contrast < 1:
            raise ConfigError("augment: flip_p must be <= 1, brightness and contrast < 1")
        q = self.jpeg_quality
        if q is not None and not (len(q) == 2 and 1 <= q[0] <= q[1] <= 100):
            raise ConfigError(f"augment.jpeg_quality: {q!r} is not (low, high) in 1..100")


def _flip_lr(value: np.ndarray) -> np.ndarray:
    """Columns reversed (the last axis) of an (..., H, W) array."""
    return np.ascontiguousarray(np.asarray(value)[..., ::-1])


def _mirror_raster(bits: np.ndarray) -> np.ndarray:
    """(..., N, N) ego-centred raster mirrored across y = 0: column c <- column N - 2 - c."""
    bits = np.asarray(bits)
    out = np.zeros_like(bits)
    out[..., :-1] = bits[..., -2::-1]
    return out


def _mirror_intrinsics(k: np.ndarray, width: int) -> np.ndarray:
    k = np.array(k, np.float32).reshape(3, 3)
    k[0, 2] = width - 1 - k[0, 2]
    return k.ravel()


def _yaw_of(pose7: np.ndarray) -> float:
    """Heading (rad) of a (x, y, z, qw, qx, qy, qz) pose."""
    _, _, _, w, x, y, z = (float(v) for v in pose7)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@functools.lru_cache(maxsize=8)
def _tokenizers(
    goal_k: int, rationale_k: int, goal_mode: str = "waypoint"
) -> tuple[GoalTokenizer, RationaleTokenizer]:
    """The built-in tokenizers, loaded once per process (they read their vocabularies)."""
    return GoalTokenizer(goal_k, goal_mode), RationaleTokenizer(rationale_k)


def _swap_sides(text: str) -> str:
    return re.sub(r"\b(left|right)\b", lambda m: "right" if m[1] == "left" else "left", text)


def mirror_record(
    rec: dict[str, Any], goal_k: int, rationale_k: int, goal_mode: str = "waypoint"
) -> dict[str, Any]:
    """A decoded record mirrored across the ego's heading line (see the module doc);
    the fields it does not hold are left out. ``camera_rgb``, when present, is the decoded
    (H, W, 3) uint8 camera image (flipped instead of the JPEG). The goal's command, intent
    and next turn swap left and right; the prompt and its ids are written again in
    ``goal_mode`` (the shards' goal mode) when the record holds that mode's columns."""
    out = dict(rec)
    widths = {}  # image width (px) of each intrinsics field, for cx -> W - 1 - cx
    if "camera_rgb" in rec:
        out["camera_rgb"] = np.ascontiguousarray(np.asarray(rec["camera_rgb"])[:, ::-1])
        widths["camera_intrinsics"] = out["camera_rgb"].shape[1]
    if "depth_valid" in rec:
        out["depth_valid"] = _flip_lr(rec["depth_valid"])
        widths["depth_intrinsics"] = out["depth_valid"].shape[-1]
    for name in ("depth_tokens", "depth_coverage"):
        if name in rec:
            out[name] = _flip_lr(rec[name]).astype(np.float32)
    if "depth_u16" in rec:
        raw = cv2.imdecode(np.frombuffer(rec["depth_u16"], np.uint8), cv2.IMREAD_UNCHANGED)
        out["depth_u16"] = cv2.imencode(".png", _flip_lr(raw))[1].tobytes()
        widths["depth_intrinsics"] = raw.shape[1]
    for name in ("camera_intrinsics", "depth_intrinsics"):
        if name in rec:
            if name not in widths:
                image = "camera_jpeg" if name == "camera_intrinsics" else "depth_valid or depth_u16"
                raise ConfigError(f"mirroring {name} needs the image's width: read {image} too")
            out[name] = _mirror_intrinsics(rec[name], widths[name])
    for name in ("map_bits", "occupancy_bits"):
        if name in rec:
            out[name] = _mirror_raster(rec[name])
    if "future_xyyaw" in rec:
        future = np.array(rec["future_xyyaw"], np.float32).reshape(-1, 3)
        future[:, 1:] *= -1
        out["future_xyyaw"] = future
    for name in ("steer_rad", "steer_can_rad"):
        if rec.get(name) is not None:
            out[name] = np.float32(-rec[name])
    if "agents" in rec:
        out["agents"] = [
            {**a, "y_m": -a["y_m"], "yaw_rad": -a["yaw_rad"], "vy_mps": -a["vy_mps"]}
            for a in rec["agents"]
        ]
    if all(k in rec for k in ("goal_east_m", "goal_north_m", "goal_yaw_deg", "ego_pose")):
        psi = _yaw_of(rec["ego_pose"])
        h = np.array([math.cos(psi), math.sin(psi)])
        v = np.array([float(rec["goal_east_m"]), float(rec["goal_north_m"])])
        east, north = 2 * float(v @ h) * h - v
        yaw = -float(rec["goal_yaw_deg"])
        out.update(
            goal_east_m=np.float32(east),
            goal_north_m=np.float32(north),
            goal_yaw_deg=np.float32(yaw),
        )
    for name, mirror in _MIRRORED_VALUES:
        if name in rec:
            out[name] = np.int8(mirror.get(int(rec[name]), int(rec[name])))
    if all(c in out for c in _MODE_COLUMNS[goal_mode]):
        prompt = render_goal(goal_mode, out)
        out["goal_prompt"] = prompt
        out["goal_token_ids"] = _tokenizers(goal_k, rationale_k, goal_mode)[0].encode(prompt)
    if "rationale" in rec and rec["rationale"] is not None:
        text = _swap_sides(rec["rationale"])
        out["rationale"] = text
        out["rationale_token_ids"] = _tokenizers(goal_k, rationale_k)[1].encode(text)
    return out


class Augment:
    """A dataset transform: decode the camera, draw and apply the augmentations, then
    ``then`` (default :func:`nova_data.reading.dataset.to_tensors`; None: the augmented record)."""

    def __init__(
        self,
        cfg: AugmentConfig,
        *,
        goal_k: int,
        rationale_k: int,
        goal_mode: str = "waypoint",
        then="tensors",
    ):
        from nova_data.reading.dataset import to_tensors

        self.cfg, self.goal_k, self.rationale_k = cfg, goal_k, rationale_k
        self.goal_mode = goal_mode
        self.then = to_tensors if then == "tensors" else then
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def columns(self, available) -> list[str]:
        """The columns to read: what the model reads plus what a flip needs."""
        from nova_data.reading.tensors import tensor_columns

        names = set(available)
        return [*tensor_columns(available), *(c for c in _FLIP_COLUMNS if c in names)]

    def __call__(self, rec: dict[str, Any]) -> Any:
        rid = str(rec.get("record_id", ""))
        rng = np.random.default_rng([self.cfg.seed, self.epoch, zlib.crc32(rid.encode())])
        flip = rng.random() < self.cfg.flip_p
        out = dict(rec)
        if "camera_jpeg" in rec:
            bgr = cv2.imdecode(np.frombuffer(rec["camera_jpeg"], np.uint8), cv2.IMREAD_COLOR)
            out["camera_rgb"] = self._photometric(bgr, rng)[:, :, ::-1]
        if flip:
            out = mirror_record(out, self.goal_k, self.rationale_k, self.goal_mode)
        if "camera_rgb" in out:
            out.pop("camera_jpeg", None)
        return self.then(out) if self.then else out

    def _photometric(self, bgr: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        c = self.cfg
        img = bgr.astype(np.float32)
        if c.brightness:
            img *= rng.uniform(1 - c.brightness, 1 + c.brightness)
        if c.contrast:
            mean = img.mean()
            img = (img - mean) * rng.uniform(1 - c.contrast, 1 + c.contrast) + mean
        img = np.clip(img, 0, 255).astype(np.uint8)
        if c.saturation or c.hue_deg:
            hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV).astype(np.float32)
            if c.hue_deg:  # OpenCV's hue is 0-180 for 0-360 degrees
                hsv[..., 0] = (hsv[..., 0] + rng.uniform(-c.hue_deg, c.hue_deg) / 2) % 180
            if c.saturation:
                hsv[..., 1] *= rng.uniform(1 - c.saturation, 1 + c.saturation)
            img = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR)
        if c.jpeg_quality is not None:
            q = int(rng.integers(c.jpeg_quality[0], c.jpeg_quality[1] + 1))
            data = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, q])[1]
            img = cv2.imdecode(data, cv2.IMREAD_COLOR)
        return img
