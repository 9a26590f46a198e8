"""PNG plots of closed-loop results, drawn with OpenCV (no plotting dependency).

* :func:`spl_histogram`: per method, the share of episodes in each SPL bin (0.1 wide).
* :func:`episode_maps`: a few episodes over the town's drivable area, north up (world
  +y up): the planned route (black), each method's driven path (its colour), the start
  (hollow circle), the goal and its radius.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import shapely

__all__ = ["episode_maps", "spl_histogram"]

# BGR, one per method in row order (expert first in the CLI's reports): ten distinct
# colours (Matplotlib's tab10), so that no two of a report's methods share one.
COLOURS = [
    (44, 160, 44),
    (40, 39, 214),
    (180, 119, 31),
    (14, 127, 255),
    (189, 103, 148),
    (75, 86, 140),
    (194, 119, 227),
    (127, 127, 127),
    (34, 189, 188),
    (207, 190, 23),
]
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _text(img, text, org, scale=0.45, colour=(0, 0, 0)) -> None:
    cv2.putText(img, text, org, _FONT, scale, colour, 1, cv2.LINE_AA)


def _write_png(path: Path, img: np.ndarray) -> None:
    """``img`` as the PNG ``path`` (its folder made); OSError when it cannot be written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"{path}: could not write the PNG")


def _colour(k: int) -> tuple[int, int, int]:
    """The colour of the ``k``-th method (row order)."""
    return COLOURS[k % len(COLOURS)]


def _fit(text: str, width_px: int, scale: float) -> str:
    """``text`` as it fits ``width_px`` at ``scale``: whole, or cut after a word with "..."."""
    if cv2.getTextSize(text, _FONT, scale, 1)[0][0] <= width_px:
        return text
    words = text.split(" ")
    while len(words) > 1:
        words.pop()
        cut = " ".join(words).rstrip(",;:") + " ..."
        if cv2.getTextSize(cut, _FONT, scale, 1)[0][0] <= width_px:
            return cut
    return "..."


def _legend(img, rows, x, y) -> None:
    for k, r in enumerate(rows):
        cv2.rectangle(img, (x, y + 16 * k - 9), (x + 12, y + 16 * k + 1), _colour(k), -1)
        _text(img, r["method"], (x + 18, y + 16 * k))


def spl_histogram(rows: list[dict], png: Path, size: tuple[int, int] = (720, 360)) -> None:
    """Grouped bars: for each SPL bin, each method's share of episodes (0..1)."""
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 50, 20, 30, 40
    bins = np.linspace(0.0, 1.0, 11)
    group = (w - left - right) / 10
    bar = group * 0.8 / max(len(rows), 1)
    cv2.line(img, (left, h - bottom), (w - right, h - bottom), (0, 0, 0), 1)
    cv2.line(img, (left, top), (left, h - bottom), (0, 0, 0), 1)
    for k, r in enumerate(rows):
        spl = np.array([e["spl"] for e in r["episodes_detail"]], float)
        counts, _ = np.histogram(np.clip(spl, 0.0, 1.0), bins=bins)
        share = counts / max(len(spl), 1)
        for b, value in enumerate(share):
            x0 = int(left + b * group + group * 0.1 + k * bar)
            y0 = int(h - bottom - value * (h - top - bottom))
            cv2.rectangle(img, (x0, y0), (int(x0 + bar) - 1, h - bottom), _colour(k), -1)
    for b in range(0, 11, 2):
        _text(img, f"{bins[b]:.1f}", (int(left + b * group) - 8, h - bottom + 16))
    _text(img, "1.0", (8, top + 4))
    _text(img, "0", (30, h - bottom))
    _text(img, "SPL per episode (share of episodes per bin)", (left, 18))
    _legend(img, rows, int(left + 3 * group), top + 14)  # over the middle bins, usually empty
    _write_png(png, img)


def episode_maps(
    drivable: shapely.Geometry,
    rows: list[dict],
    png: Path,
    *,
    episodes: int = 3,
    panel_px: int = 420,
    goal_radius_m: float = 3.0,
) -> None:
    """One panel per episode (the first ``episodes``), every method's path on it."""
    n = min(episodes, min(len(r["episodes_detail"]) for r in rows))
    panels = [_panel(drivable, rows, i, panel_px, goal_radius_m) for i in range(n)]
    sheet = np.concatenate(panels, axis=1) if panels else np.full((64, 64, 3), 255, np.uint8)
    legend = np.full((18 * len(rows) + 10, sheet.shape[1], 3), 255, np.uint8)
    _legend(legend, rows, 10, 16)
    _write_png(png, np.concatenate([sheet, legend], axis=0))


class _View:
    """World metres -> panel pixels: a square of ``span`` m from ``origin``, north up."""

    def __init__(self, points: np.ndarray, panel_px: int, margin_m: float = 15.0) -> None:
        lo, hi = points.min(0) - margin_m, points.max(0) + margin_m
        self.span = float((hi - lo).max())
        self.origin = (lo + hi) / 2 - self.span / 2
        self.size = panel_px
        self.scale = panel_px / self.span  # px per metre

    def px(self, xy) -> np.ndarray:
        xy = np.asarray(xy, float).reshape(-1, 2)
        u = (xy[:, 0] - self.origin[0]) * self.scale
        v = self.size - (xy[:, 1] - self.origin[1]) * self.scale
        return np.stack([u, v], 1).round().astype(np.int32)

    def box(self) -> shapely.Geometry:
        x0, y0 = self.origin
        return shapely.box(x0, y0, x0 + self.span, y0 + self.span)


def _panel(drivable, rows: list[dict], i: int, panel_px: int, goal_radius_m: float) -> np.ndarray:
    first = rows[0]["episodes_detail"][i]
    route = np.asarray(first["route_xy"], float).reshape(-1, 2)
    paths = [np.asarray(r["episodes_detail"][i]["trajectory"], float)[:, :2] for r in rows]
    view = _View(np.concatenate([route, *paths]), panel_px)
    img = np.full((panel_px, panel_px, 3), 255, np.uint8)
    area = shapely.intersection(drivable, view.box())
    for poly in getattr(area, "geoms", [area]):
        if isinstance(poly, shapely.Polygon) and not poly.is_empty:
            cv2.fillPoly(img, [view.px(poly.exterior.coords)], (215, 215, 215))
            for hole in poly.interiors:
                cv2.fillPoly(img, [view.px(hole.coords)], (255, 255, 255))
    cv2.polylines(img, [view.px(route)], False, (0, 0, 0), 1, cv2.LINE_AA)
    for k, path in enumerate(paths):
        cv2.polylines(img, [view.px(path)], False, _colour(k), 2, cv2.LINE_AA)
    start = tuple(int(c) for c in view.px(route[:1])[0])
    goal = tuple(int(c) for c in view.px(first["goal_xy"])[0])
    cv2.circle(img, start, 6, (0, 0, 0), 2)
    cv2.circle(img, goal, max(int(goal_radius_m * view.scale), 3), (0, 0, 0), 2)
    cv2.drawMarker(img, goal, (0, 0, 0), cv2.MARKER_CROSS, 12, 2)
    _text(img, f"episode {first['episode']}", (8, 18), 0.5)
    # One caption line per method, in its colour, from the bottom up: its outcome, cut at
    # a word with an ellipsis where it does not fit the panel.
    for k, r in enumerate(reversed(rows)):
        y = panel_px - 8 - 13 * k
        colour = _colour(len(rows) - 1 - k)
        cv2.rectangle(img, (8, y - 8), (16, y), colour, -1)
        _text(img, _fit(r["episodes_detail"][i]["reason"], panel_px - 30, 0.35), (20, y), 0.35)
    cv2.rectangle(img, (0, 0), (panel_px - 1, panel_px - 1), (120, 120, 120), 1)
    return img
