"""Goals: route waypoints, the next target waypoint, the goal prompt and its token ids.

The episode route is the expert's path from the first to the last frame. Waypoints sit
every ``spacing_m`` along it (and at its end). The next target waypoint is the first one at
least ``lookahead_m`` ahead of the ego along the path (the last one near the end):
g = (east offset m, north offset m, yaw deg), yaw = bearing of the waypoint relative to the
ego heading, counter-clockwise positive, in (-180, 180]. Prompt format (docs/goal-prompt.md):
``<goal> east={east:.1f}m, north={north:.1f}m, yaw={yaw:.0f}° </goal>``.

``GoalConfig.mode`` chooses which goal form the prompt states (:data:`GOAL_MODES`):
``waypoint`` (the above), ``command``, ``intent`` or ``route_text``, derived from the same
route (:mod:`nova_data.features.route_goal`) and written with the templates of
``schemas/goal_modes.v1.json`` (:func:`render_goal`). Every record carries the values of
all four modes as columns, so any mode's prompt can be written again from a record.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nova_data.config.settings import setting
from nova_data.errors import ConfigError
from nova_data.features.route_goal import COMMANDS, INTENTS, ROUTE_TURNS

__all__ = [
    "GOAL_COLUMNS",
    "GOAL_MODES",
    "GoalConfig",
    "GoalTokenizer",
    "HuggingFaceGoalTokenizer",
    "goal_prompt",
    "load_tokenizer_json",
    "next_goal",
    "path_arclength",
    "render_goal",
]

GOAL_MODES = ("waypoint", "command", "intent", "route_text")
# The record columns every mode's prompt is written from (render_goal's ``values``).
GOAL_COLUMNS = (
    "goal_east_m",
    "goal_north_m",
    "goal_yaw_deg",
    "goal_command",
    "goal_intent",
    "goal_route_turn",
    "goal_route_distance_m",
)

_PROMPT = re.compile(
    r"<goal> east=(-?\d+(?:\.\d+)?)m, north=(-?\d+(?:\.\d+)?)m, yaw=(-?\d+(?:\.\d+)?)° </goal>"
)


@dataclass(frozen=True)
class GoalConfig:
    """``spacing_m`` / ``lookahead_m``: the waypoints (module docstring); ``mode``: the
    prompt's form (GOAL_MODES); ``command_horizon_s`` / ``command_lateral_m``: the driving
    command's horizon and lateral threshold (the nuScenes planning baselines' 3 s and 2 m);
    ``turn_angle_deg`` / ``turn_window_m``: a turn is a heading change of at least this
    much within this much route; ``intent_horizon_m``: a turn this close along the route
    sets the intent (:mod:`nova_data.features.route_goal`)."""

    spacing_m: float = setting(5.0, "Waypoint spacing, m.", low=1e-3, cli=None)
    lookahead_m: float = setting(
        10.0, "Next waypoint at least this far ahead, m.", low=0.0, cli=None
    )
    mode: str = setting("waypoint", "The prompt's form.", choices=GOAL_MODES, cli=None)
    command_horizon_s: float = setting(3.0, "Driving command horizon, s.", low=0.0, cli=None)
    command_lateral_m: float = setting(
        2.0, "Driving command lateral threshold, m.", low=0.0, cli=None
    )
    turn_angle_deg: float = setting(
        30.0, "A turn's least heading change, deg.", low=1e-3, high=180.0, cli=None
    )
    turn_window_m: float = setting(
        20.0, "Route length a turn is measured over, m.", low=1.0, cli=None
    )
    intent_horizon_m: float = setting(
        30.0, "A turn this close along the route sets the intent, m.", low=0.0, cli=None
    )


def path_arclength(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """(M,) cumulative distance along an (M, 2) path, m."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])


def next_goal(
    path_xy: NDArray[np.float64], s_ego_m: float, ego_xy, ego_yaw_rad: float, cfg: GoalConfig
) -> tuple[float, float, float]:
    """(east m, north m, yaw deg) of the next target waypoint for an ego at arc length s."""
    s = path_arclength(path_xy)
    stations = np.append(np.arange(0.0, s[-1], cfg.spacing_m), s[-1])
    ahead = stations[stations >= s_ego_m + cfg.lookahead_m]
    target = ahead[0] if len(ahead) else stations[-1]
    wx, wy = np.interp(target, s, path_xy[:, 0]), np.interp(target, s, path_xy[:, 1])
    east, north = float(wx - ego_xy[0]), float(wy - ego_xy[1])
    bearing = math.degrees(math.atan2(north, east) - ego_yaw_rad)
    yaw = -((-bearing + 180.0) % 360.0 - 180.0)  # wrap into (-180, 180]
    if math.hypot(east, north) < 1e-6:
        yaw = 0.0
    return east, north, yaw


def goal_prompt(east_m: float, north_m: float, yaw_deg: float) -> str:
    """The prompt text; yaw rounds to whole degrees in (-180, 180] (-180 is written 180)."""
    yaw = round(yaw_deg)
    yaw = 180 if yaw <= -180 else yaw
    # "+ 0.0" turns a rounded -0.0 into 0.0 so the text never shows "-0.0".
    east, north = round(east_m, 1) + 0.0, round(north_m, 1) + 0.0
    return f"<goal> east={east:.1f}m, north={north:.1f}m, yaw={yaw:d}° </goal>"


@functools.cache
def goal_templates() -> dict[str, Any]:
    """The goal modes' templates and value names (``schemas/goal_modes.v1.json``)."""
    text = resources.files("nova_data.schemas").joinpath("goal_modes.v1.json").read_text()
    return json.loads(text)


def _route_distance(distance_m: float) -> int:
    """A route-text distance: rounded to the template's step, at most its maximum, m."""
    spec = goal_templates()["route_text"]
    step = spec["distance_step_m"]
    return int(min(round(float(distance_m) / step) * step, spec["distance_max_m"]))


def render_goal(mode: str, values: Mapping[str, Any]) -> str:
    """The goal prompt of ``mode`` from a record's goal columns (GOAL_COLUMNS; a mode reads
    only its own)."""
    if mode == "waypoint":
        return goal_prompt(values["goal_east_m"], values["goal_north_m"], values["goal_yaw_deg"])
    spec = goal_templates()
    if mode in ("command", "intent"):
        names = spec[mode]["names"]
        return spec[mode]["text"].format(name=names[int(values[f"goal_{mode}"])])
    if mode == "route_text":
        route = spec["route_text"]
        turn, distance = int(values["goal_route_turn"]), values["goal_route_distance_m"]
        if turn == 0:
            return route["continue"].format(distance_m=_route_distance(distance))
        return route["turn"].format(
            direction=route["directions"][turn], distance_m=_route_distance(distance)
        )
    raise ConfigError(f"goal mode {mode!r} is not one of {GOAL_MODES}")


def _template_pattern(template: str, groups: Mapping[str, str]) -> re.Pattern:
    """A regular expression of ``template`` with each ``{name}`` a named group."""
    pattern = re.escape(template)
    for name, alternatives in groups.items():
        pattern = pattern.replace(re.escape("{" + name + "}"), f"(?P<{name}>{alternatives})")
    return re.compile(pattern)


class GoalTokenizer:
    """The built-in tokenizer of one goal mode. The waypoint vocabulary is
    ``schemas/goal_vocab.v1.json`` (``vocab_size`` 847, the ids of every waypoint prompt
    unchanged); the other modes' ids follow it (``schemas/goal_modes.v1.json``): the three
    commands, the four intents, the route text's three kinds (continue, turn left, turn
    right) and its distance bins, one per template step."""

    def __init__(self, k: int = 8, mode: str = "waypoint") -> None:
        spec = json.loads(
            resources.files("nova_data.schemas").joinpath("goal_vocab.v1.json").read_text()
        )
        if k < 5:
            raise ConfigError(f"goal_k: the built-in goal tokenizer needs k >= 5, got {k}")
        if mode not in GOAL_MODES:
            raise ConfigError(f"goal mode {mode!r} is not one of {GOAL_MODES}")
        self.k, self.mode = k, mode
        self.specials = spec["specials"]
        self.bins = spec["bins"]
        self.offsets, offset = {}, len(self.specials)
        for name in ("east", "north", "yaw"):
            b = self.bins[name]
            self.offsets[name] = offset
            offset += round((b["max"] - b["min"]) / b["step"]) + 1
        self.waypoint_vocab_size = offset
        modes = goal_templates()
        route = modes["route_text"]
        self.mode_offsets = {"command": offset, "intent": offset + len(COMMANDS)}
        self.mode_offsets["route_kind"] = self.mode_offsets["intent"] + len(INTENTS)
        self.mode_offsets["route_distance"] = self.mode_offsets["route_kind"] + len(ROUTE_TURNS)
        distance_bins = route["distance_max_m"] // route["distance_step_m"] + 1
        full = self.mode_offsets["route_distance"] + distance_bins
        self.vocab_size = self.waypoint_vocab_size if mode == "waypoint" else full
        names = {m: "|".join(map(re.escape, modes[m]["names"])) for m in ("command", "intent")}
        self._patterns = {
            m: _template_pattern(modes[m]["text"], {"name": names[m]})
            for m in ("command", "intent")
        }
        directions = "|".join(re.escape(d) for d in route["directions"] if d)
        self._patterns["turn"] = _template_pattern(
            route["turn"], {"direction": directions, "distance_m": r"\d+"}
        )
        self._patterns["continue"] = _template_pattern(route["continue"], {"distance_m": r"\d+"})

    def _bin(self, name: str, value: float) -> int:
        b = self.bins[name]
        n = round((b["max"] - b["min"]) / b["step"])
        return self.offsets[name] + int(np.clip(round((value - b["min"]) / b["step"]), 0, n))

    def encode(self, prompt: str) -> NDArray[np.int32]:
        """(k,) int32 ids of a goal prompt of this tokenizer's mode; ValueError for text
        not in that mode's format."""
        if self.mode == "waypoint":
            m = _PROMPT.fullmatch(prompt.strip())
            if m is None:
                raise ValueError(f"not a goal prompt: {prompt!r}")
            east, north, yaw = (float(v) for v in m.groups())
            ids = [self._bin("east", east), self._bin("north", north), self._bin("yaw", yaw)]
        else:
            ids = self._mode_ids(prompt.strip())
        ids = [1, *ids, 2]
        return np.array(ids + [0] * (self.k - len(ids)), np.int32)

    def _mode_ids(self, prompt: str) -> list[int]:
        modes, off = goal_templates(), self.mode_offsets
        if self.mode in ("command", "intent"):
            m = self._patterns[self.mode].fullmatch(prompt)
            if m is None:
                raise ValueError(f"not a {self.mode} goal prompt: {prompt!r}")
            return [off[self.mode] + modes[self.mode]["names"].index(m["name"])]
        step = modes["route_text"]["distance_step_m"]
        turn = self._patterns["turn"].fullmatch(prompt)
        m = turn or self._patterns["continue"].fullmatch(prompt)
        if (
            m is None
            or int(m["distance_m"]) % step
            or int(m["distance_m"]) > (modes["route_text"]["distance_max_m"])
        ):
            raise ValueError(f"not a route_text goal prompt: {prompt!r}")
        kind = modes["route_text"]["directions"].index(m["direction"]) if turn else 0
        return [off["route_kind"] + kind, off["route_distance"] + int(m["distance_m"]) // step]

    def decode_values(self, ids) -> dict[str, Any]:
        """The goal columns this mode's ids state (of GOAL_COLUMNS), for
        :func:`render_goal`: ``render_goal(mode, decode_values(encode(p))) == p``."""
        if self.mode == "waypoint":
            east, north, yaw = self.decode(ids)
            return {"goal_east_m": east, "goal_north_m": north, "goal_yaw_deg": yaw}
        ids, off = [int(i) for i in ids], self.mode_offsets
        if self.mode in ("command", "intent"):
            return {f"goal_{self.mode}": ids[1] - off[self.mode]}
        step = goal_templates()["route_text"]["distance_step_m"]
        return {
            "goal_route_turn": ids[1] - off["route_kind"],
            "goal_route_distance_m": float((ids[2] - off["route_distance"]) * step),
        }

    def decode(self, ids) -> tuple[float, float, float]:
        """(east, north, yaw) back from waypoint ids, to within half a bin step."""
        out = []
        for name, i in zip(("east", "north", "yaw"), list(ids)[1:4]):
            b = self.bins[name]
            out.append(b["min"] + (int(i) - self.offsets[name]) * b["step"])
        return out[0], out[1], out[2]


def load_tokenizer_json(path: Path):
    """The encoder of a Hugging Face ``tokenizer.json`` (optional extra ``tokenizers``):
    an object whose ``encode(text)`` gives ``.ids``. ConfigError names a missing extra or
    a file that is not a tokenizer."""
    try:
        from tokenizers import Tokenizer
    except ImportError as exc:
        raise ConfigError(
            "tokenizer.json support needs the optional extra tokenizers: "
            "pip install 'nova-data[tokenizers]'"
        ) from exc
    if not Path(path).is_file():
        raise ConfigError(f"{path}: tokenizer file not found")
    try:
        spec = Tokenizer.from_file(str(path))
    except Exception as exc:  # the library raises its own (untyped) errors
        raise ConfigError(f"{path}: not a tokenizer.json ({exc})") from None
    # tokenizers >= 1.0 splits the editable spec from the encoder: compile() gives the
    # object with encode(); before 1.0 the Tokenizer encodes itself.
    return spec.compile() if hasattr(spec, "compile") else spec


class HuggingFaceGoalTokenizer:
    """Any Hugging Face ``tokenizer.json`` (optional extra ``tokenizers``), padded / cut to k."""

    def __init__(self, path: Path, k: int = 8, pad_id: int = 0) -> None:
        self.tok = load_tokenizer_json(path)
        self.k, self.pad_id = k, pad_id

    def encode(self, prompt: str) -> NDArray[np.int32]:
        ids = self.tok.encode(prompt).ids[: self.k]
        return np.array(ids + [self.pad_id] * (self.k - len(ids)), np.int32)
