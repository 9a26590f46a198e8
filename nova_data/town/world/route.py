"""A route: lanes chained through the lane graph, resampled to a uniform-step path."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from nova_data.town.world.network import RoadNetwork
from nova_data.town.world.polyline import arc_lengths, resample

__all__ = ["ROUTE_STEP_M", "Route"]

ROUTE_STEP_M = 0.5


class Route:
    """Lanes ``lane_ids`` joined end to end and resampled every ~``ROUTE_STEP_M`` metres.

    ``points`` (N, 2) world metres; ``s`` (N,) arc length from the route's start;
    ``curvature`` (N,) 1/m, signed (left positive); ``stops`` lists (s_m, stop_line_id)
    of the stop lines the route crosses, in order.
    """

    def __init__(
        self,
        net: RoadNetwork,
        lane_ids: list[str],
        start_s_m: float = 0.0,
        end_s_m: float | None = None,
    ) -> None:
        self.net = net
        self.lane_ids = list(lane_ids)
        self._start = start_s_m
        self._end = end_s_m
        self._build()

    def _build(self) -> None:
        pieces, lane_start = [], []
        offset = 0.0
        stop_of_lane = {
            lane: (sid, s)
            for sid, sl in self.net.stop_lines.items()
            for lane, s in sl.stop_s_m.items()
        }
        self.stops: list[tuple[float, str]] = []
        for k, lane_id in enumerate(self.lane_ids):
            line = self.net.lanes[lane_id].centerline
            s = arc_lengths(line)
            lo = self._start if k == 0 else 0.0
            hi = self._end if (k == len(self.lane_ids) - 1 and self._end is not None) else s[-1]
            keep = (s > lo) & (s < hi)
            xs = np.interp([lo, hi], s, line[:, 0])
            ys = np.interp([lo, hi], s, line[:, 1])
            seg = np.concatenate([[[xs[0], ys[0]]], line[keep], [[xs[1], ys[1]]]])
            lane_start.append(offset - lo)
            if lane_id in stop_of_lane:
                sid, s_stop = stop_of_lane[lane_id]
                if lo <= s_stop <= hi:
                    self.stops.append((offset + s_stop - lo, sid))
            pieces.append(seg if k == 0 else seg[1:])
            offset += hi - lo
        raw = np.concatenate(pieces)
        raw = raw[np.concatenate([[True], np.linalg.norm(np.diff(raw, axis=0), axis=1) > 1e-6])]
        self.points = resample(raw, ROUTE_STEP_M)
        self.s = arc_lengths(self.points)
        self.lane_start_s = lane_start
        self.curvature = _curvature(self.points)

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    def extend(self, lane_id: str) -> None:
        self.lane_ids.append(lane_id)
        self._end = None
        self._build()

    def index_at(self, s_m: float) -> int:
        return int(np.clip(np.searchsorted(self.s, s_m), 0, len(self.s) - 1))

    def locate(self, xy: NDArray[np.float64], near_s_m: float) -> float:
        """Arc length of the route point closest to ``xy`` within [near_s - 5, near_s + 15] m."""
        lo, hi = self.index_at(near_s_m - 5.0), self.index_at(near_s_m + 15.0) + 1
        d = np.sum((self.points[lo:hi] - xy) ** 2, axis=1)
        return float(self.s[lo + int(np.argmin(d))])


def _curvature(points: NDArray[np.float64]) -> NDArray[np.float64]:
    d = np.gradient(points, axis=0)
    dd = np.gradient(d, axis=0)
    num = d[:, 0] * dd[:, 1] - d[:, 1] * dd[:, 0]
    den = np.maximum(np.sum(d**2, axis=1) ** 1.5, 1e-9)
    return num / den
