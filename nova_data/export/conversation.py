"""One record as a conversation (system, user, assistant), and the answer parsed back.

The conversation is data: ``schemas/conversation.v1.json`` (or a user's file of the same
keys, ``--template FILE``). Placeholders are filled from the record and the dataset's
settings; numbers use the template's formats, so parsing an answer gives back the
record's action at the printed precision (the default: steering to 0.0001 rad, speed to
0.01 m/s, waypoints to 0.01 m). :func:`stated_action` is the record's action as the
answer states it, what a text answer is scored against.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from nova_data.errors import ConfigError
from nova_data.export.map_text import MapFacts, map_facts

__all__ = [
    "VIEWS",
    "Conversation",
    "ParsedAnswer",
    "Template",
    "load_template",
    "parse_answer",
    "read_answer",
    "render",
    "stated_action",
]

VIEWS = ("camera", "map", "depth")  # images a conversation can show, in this order
_KEYS = (
    "version",
    "image_token",
    "system",
    "view_names",
    "views",
    "user",
    "image_line",
    "assistant",
    "waypoints",
    "waypoint",
    "waypoint_separator",
    "numbers",
    "answer_pattern",
    "waypoints_pattern",
    "waypoint_pattern",
    "map_colours",
    "map_colour_names",
    "depth_max_m",
)
_NUMBERS = ("steer_rad", "speed_mps", "waypoint_m", "past_speed_mps")
# Optional, for ``export --map-text``: the line and its phrases (a template without them
# exports without the map in words).
MAP_PHRASES = (
    "lanes",
    "no_lanes",
    "junction",
    "no_junction",
    "crossing",
    "no_crossing",
    "stop_line",
    "no_stop_line",
)


@dataclass(frozen=True)
class Template:
    """A loaded conversation template (the keys of schemas/conversation.v1.json)."""

    raw: dict[str, Any]
    source: str  # where it was read from, for error messages and the dataset card

    def __getitem__(self, key: str) -> Any:
        return self.raw[key]


@dataclass(frozen=True)
class Conversation:
    system: str
    user: str
    assistant: str
    views: tuple[str, ...]  # one image per view, in this order, where the user turn has them
    image_token: str = "<image>"  # marks each view's image in ``user``, once per view

    def user_parts(self) -> list[str | int]:
        """The user turn as text and image blocks in order, the image token taken out:
        text pieces (non-empty str) and each view's index (int) where its token stood."""
        pieces = self.user.split(self.image_token)
        out: list[str | int] = []
        for k, text in enumerate(pieces):
            if k:
                out.append(k - 1)
            if text:
                out.append(text)
        return out


@dataclass(frozen=True)
class ParsedAnswer:
    steer_rad: float
    speed_mps: float
    waypoints: tuple[tuple[float, float], ...]  # (x, y) m, ego frame; () when not given


def load_template(path: Path | None = None) -> Template:
    """The template at ``path`` (JSON), or the built-in one; ConfigError names a missing
    key, a bad number format or a pattern that does not compile."""
    if path is None:
        text = resources.files("nova_data.schemas").joinpath("conversation.v1.json").read_text()
        where = "schemas/conversation.v1.json"
    else:
        where = str(path)
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{where}: cannot read the conversation template ({exc})") from None
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: a conversation template is a JSON object")
    missing = [k for k in _KEYS if k not in raw]
    if missing:
        raise ConfigError(f"{where}: missing key(s) {missing}")
    for name in _NUMBERS:
        fmt = raw["numbers"].get(name) if isinstance(raw["numbers"], dict) else None
        try:
            format(1.5, fmt)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: numbers.{name}: {fmt!r} is not a number format") from None
    for key in ("answer_pattern", "waypoints_pattern", "waypoint_pattern"):
        try:
            re.compile(raw[key])
        except (re.error, TypeError) as exc:
            raise ConfigError(f"{where}: {key} does not compile ({exc})") from None
    groups = re.compile(raw["answer_pattern"]).groupindex
    if not {"steer_rad", "speed_mps"} <= set(groups):
        raise ConfigError(f"{where}: answer_pattern needs the groups steer_rad and speed_mps")
    for key in ("views", "view_names"):
        for view in VIEWS:
            if not isinstance(raw[key], dict) or view not in raw[key]:
                raise ConfigError(f"{where}: {key} has no {view!r}")
    _check_values(raw, where)
    _check_map_text(raw, where)
    template = Template(raw, where)
    _check_round_trip(template)
    return template


# The template's text keys: each a string (views, view_names, map_colour_names: a
# string per entry).
_TEXT_KEYS = (
    "image_token",
    "system",
    "user",
    "image_line",
    "assistant",
    "waypoints",
    "waypoint",
    "waypoint_separator",
)


def _check_values(raw: dict[str, Any], where: str) -> None:
    """ConfigError naming the key of a value of the wrong kind: text that is not a
    string, a map colour that is not three 0-255 integers, a depth range that is not a
    positive finite number of metres."""
    for key in _TEXT_KEYS:
        if not isinstance(raw[key], str):
            raise ConfigError(f"{where}: {key} is {raw[key]!r}, not a string")
    for key in ("views", "view_names", "map_colour_names"):
        if not isinstance(raw[key], dict):
            raise ConfigError(f"{where}: {key} is not an object of strings")
        for name, text in raw[key].items():
            if not isinstance(text, str):
                raise ConfigError(f"{where}: {key}.{name} is {text!r}, not a string")
    colours = raw["map_colours"]
    if not isinstance(colours, dict) or not colours:
        raise ConfigError(f"{where}: map_colours is not an object of layer colours")
    for name, rgb in colours.items():
        ints = isinstance(rgb, list) and len(rgb) == 3
        ints = ints and all(isinstance(c, int) and not isinstance(c, bool) for c in rgb)
        if not ints or not all(0 <= c <= 255 for c in rgb):
            raise ConfigError(f"{where}: map_colours.{name} is {rgb!r}, not [r, g, b] in 0-255")
    depth = raw["depth_max_m"]
    number = isinstance(depth, (int, float)) and not isinstance(depth, bool)
    if not (number and math.isfinite(depth) and depth > 0):
        raise ConfigError(f"{where}: depth_max_m is {depth!r}, not a distance in m above 0")


def _check_map_text(raw: dict[str, Any], where: str) -> None:
    """ConfigError unless the map-text keys are all there with strings (or all absent)."""
    given = [k for k in ("map_text", "map_phrases") if k in raw]
    if not given:
        return
    if len(given) == 1:
        raise ConfigError(f"{where}: map_text and map_phrases go together ({given[0]} alone)")
    phrases = raw["map_phrases"]
    if not isinstance(raw["map_text"], str) or not isinstance(phrases, dict):
        raise ConfigError(f"{where}: map_text is a string and map_phrases an object")
    missing = [p for p in MAP_PHRASES if not isinstance(phrases.get(p), str)]
    if missing:
        raise ConfigError(f"{where}: map_phrases has no text for {missing}")
    try:
        format(1.5, raw["numbers"].get("map_m"))
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: numbers.map_m is not a number format") from None


def has_map_text(template: Template) -> bool:
    """Whether the template can put the map in words (its map_text keys)."""
    return "map_text" in template.raw and "{map_text}" in template["user"]


def _map_line(template: Template, facts: MapFacts, reach_m: float) -> str:
    """The user turn's map line of ``facts`` (reach_m: how far ahead the vectors see)."""
    p = template["map_phrases"]

    def dist(value: float | None, yes: str, no: str) -> str:
        m = _num(template, "map_m", reach_m if value is None else value)
        return p[no if value is None else yes].format(m=m)

    lanes = p["lanes"].format(n=facts.lanes) if facts.lanes else p["no_lanes"]
    return template["map_text"].format(
        lanes=lanes,
        junction=dist(facts.junction_m, "junction", "no_junction"),
        crossing=dist(facts.crossing_m, "crossing", "no_crossing"),
        stop_line=dist(facts.stop_line_m, "stop_line", "no_stop_line"),
    )


# What the round trip renders: every placeholder filled, numbers of both signs.
_PROBE = {
    "goal_prompt": "<goal> east=12.3m, north=-4.5m, yaw=-20\u00b0 </goal>",
    "rationale": "cruising",
    "steer_rad": -0.1234,
    "speed_mps": 7.89,
    "past_speed_mps": [7.8, 7.5],
    "future_xyyaw": [[3.9, -0.2, 0.0], [7.8, -0.6, 0.0]],
    "future_valid": [True, True],
}


def _check_round_trip(template: Template) -> None:
    """ConfigError unless a record renders with every view and waypoints, and the answer
    parses back to the action and waypoints as written (a number format the template's
    own patterns cannot read would leave every answer unparseable)."""
    where = template.source
    try:
        conv = render(template, _PROBE, views=VIEWS, map_layers=("lane",), waypoints=True)
    except (KeyError, IndexError, ValueError, AttributeError, TypeError) as exc:
        raise ConfigError(f"{where}: a placeholder cannot be filled ({exc!r})") from None
    parsed, why = read_answer(template, conv.assistant)
    if parsed is None:
        raise ConfigError(f"{where}: its own answer does not parse back ({why})")
    if "map_text" in template.raw:
        try:
            _map_line(template, MapFacts(2, 12.0, None, 30.0), 30.0)
        except (KeyError, IndexError, ValueError, AttributeError, TypeError) as exc:
            raise ConfigError(
                f"{where}: a map_text placeholder cannot be filled ({exc!r})"
            ) from None
    stated = stated_action(template, _PROBE)
    if (parsed.steer_rad, parsed.speed_mps) != stated:
        raise ConfigError(
            f"{where}: its answer reads back as {parsed.steer_rad}, {parsed.speed_mps}, "
            f"not the written {stated[0]}, {stated[1]} (numbers vs answer_pattern)"
        )
    points = [
        (_rounded(template, "waypoint_m", x), _rounded(template, "waypoint_m", y))
        for x, y, _ in _PROBE["future_xyyaw"]
    ]
    if list(parsed.waypoints) != points:
        raise ConfigError(
            f"{where}: its waypoints read back as {list(parsed.waypoints)}, not {points} "
            "(waypoint / waypoints vs their patterns)"
        )


def _num(template: Template, name: str, value: float) -> str:
    return format(float(value), template["numbers"][name])


def _rounded(template: Template, name: str, value: float) -> float:
    return float(_num(template, name, value))


def _future_points(record: dict[str, Any]) -> list[tuple[float, float]]:
    """The valid leading future (x, y) of a record: up to its first invalid step."""
    future = np.asarray(record["future_xyyaw"], np.float64).reshape(-1, 3)
    valid = np.asarray(record["future_valid"], bool).ravel()
    points = []
    for (x, y, _), ok in zip(future, valid):
        if not ok:
            break
        points.append((float(x), float(y)))
    return points


def render(
    template: Template,
    record: dict[str, Any],
    *,
    views: tuple[str, ...] = ("camera",),
    map_layers: tuple[str, ...] = (),
    past_dt_s: float = 0.5,
    waypoints: bool = False,
    map_reach_m: float | None = None,
) -> Conversation:
    """The conversation of one decoded record (``goal_prompt``, ``rationale``,
    ``steer_rad``, ``speed_mps``, ``past_speed_mps``, and ``future_xyyaw`` /
    ``future_valid`` when ``waypoints``); ``map_layers``: the dataset's layer names;
    ``map_reach_m``: put the map in words from the record's vector columns
    (:mod:`nova_data.export.map_text`), which reach this far ahead (None: no map line)."""
    unknown = [v for v in views if v not in VIEWS]
    if unknown:
        raise ConfigError(f"views: {unknown} are not among {list(VIEWS)}")
    views = tuple(v for v in VIEWS if v in views)
    names = template["map_colour_names"]
    legend = ", ".join(names.get(layer, layer) for layer in map_layers)
    described = {v: template["views"][v].format(map_legend=legend) for v in views}
    names_of = [template["view_names"][v] for v in views]
    view_list = (
        names_of[0] if len(names_of) == 1 else f"{', '.join(names_of[:-1])} and {names_of[-1]}"
    )
    images = "".join(
        template["image_line"].format(image_token=template["image_token"], view=described[v])
        for v in views
    )
    past = np.asarray(record.get("past_speed_mps", ()), np.float64).ravel()
    fill = {
        "view_list": view_list,
        "images": images,
        "goal_prompt": record["goal_prompt"],
        "past_speeds": ", ".join(_num(template, "past_speed_mps", s) for s in past),
        "past_dt_s": format(past_dt_s, "g"),
        "map_text": ""
        if map_reach_m is None
        else _map_line(template, map_facts(record, map_reach_m), map_reach_m),
    }
    wp = ""
    if waypoints:
        pts = [
            template["waypoint"].format(
                x=_num(template, "waypoint_m", x), y=_num(template, "waypoint_m", y)
            )
            for x, y in _future_points(record)
        ]
        wp = template["waypoints"].format(points=template["waypoint_separator"].join(pts))
    answer = {
        "rationale": record.get("rationale") or "",
        "steer_rad": _num(template, "steer_rad", record["steer_rad"]),
        "speed_mps": _num(template, "speed_mps", record["speed_mps"]),
        "waypoints": wp,
    }
    try:
        conv = Conversation(
            template["system"].format(**fill),
            template["user"].format(**fill),
            template["assistant"].format(**answer),
            views,
            template["image_token"],
        )
    except (KeyError, IndexError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{template.source}: a placeholder cannot be filled ({exc!r})") from None
    found = conv.user.count(conv.image_token)
    if found != len(views):
        raise ConfigError(
            f"{template.source}: the user turn holds {found} image token(s) "
            f"{conv.image_token!r} for {len(views)} view(s); each view's image_line gives one"
        )
    return conv


def parse_answer(template: Template, text: str) -> ParsedAnswer | None:
    """The action of a text answer, or None when it does not parse (:func:`read_answer`)."""
    return read_answer(template, text)[0]


def _finite32(value: float) -> bool:
    """Finite as the scores store it (float32: 1e300 overflows to inf there)."""
    return math.isfinite(value) and abs(value) <= _FLOAT32_MAX


_FLOAT32_MAX = float(np.finfo(np.float32).max)


def read_answer(template: Template, text: object) -> tuple[ParsedAnswer | None, str]:
    """The action (and stated waypoints) of a text answer, or None and why it does not
    parse: not text, no action line, or a number (action or waypoint) that is not finite
    in float32."""
    if not isinstance(text, str):
        return None, "the answer is not text"
    match = re.search(template["answer_pattern"], text)
    if match is None:
        return None, "no action line the template's answer pattern reads"
    try:
        steer, speed = float(match["steer_rad"]), float(match["speed_mps"])
    except (TypeError, ValueError):
        return None, "the action's numbers do not read"
    if not (_finite32(steer) and _finite32(speed)):
        return None, f"the action ({steer:.3g}, {speed:.3g}) is not finite in float32"
    points: list[tuple[float, float]] = []
    wp = re.search(template["waypoints_pattern"], text)
    if wp is not None:
        for p in re.finditer(template["waypoint_pattern"], wp["points"]):
            try:
                x, y = float(p["x"]), float(p["y"])
            except (TypeError, ValueError):
                return None, "a waypoint's numbers do not read"
            if not (_finite32(x) and _finite32(y)):
                return None, f"a waypoint ({x:.3g}, {y:.3g}) is not finite in float32"
            points.append((x, y))
    return ParsedAnswer(steer, speed, tuple(points)), ""


def stated_action(template: Template, record: dict[str, Any]) -> tuple[float, float]:
    """The record's (steer_rad, speed_mps) rounded as the template prints them."""
    return (
        _rounded(template, "steer_rad", record["steer_rad"]),
        _rounded(template, "speed_mps", record["speed_mps"]),
    )
