"""Hand-built NAVSIM scenes for the EPDMS tests: a straight two-way road along x (the ego's
lane centred on y = 0, the oncoming lane on y = +3.5), its drivable area |y| < 5.5 m, and
plans as (T, 3) poses at 0.5 s."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from nova_data.drive.scoring.navsim.scene import NavsimScene
from nova_data.drive.scoring.navsim.tracking import SPEED, STATE_SIZE, STEPS

STEP_S = 0.5
EGO = (4.5, 1.9, 0.9)  # length, width, rear overhang (m)
WHEELBASE_M = 2.588
ROAD_HALF_WIDTH_M = 5.5
RES_M, PIXELS = 0.5, 400  # a 200 m square raster around the origin


def road_mask(half_width_m: float = ROAD_HALF_WIDTH_M, x_max_m: float = 1e9) -> np.ndarray:
    """(PIXELS, PIXELS) drivable where |y| < half_width_m and x < x_max_m (the records'
    raster convention: row along -x, column along -y, pixel k centred at r - (k + 1) res)."""
    r = RES_M * PIXELS / 2
    centres = r - (np.arange(PIXELS) + 1) * RES_M
    x, y = centres[:, None], centres[None, :]
    return (np.abs(y) < half_width_m) & (x < x_max_m)


def straight(speed_mps: float, seconds: float = 4.0, y_m: float = 0.0) -> np.ndarray:
    """(T, 3) poses at STEP_S driving along x at a constant speed."""
    t = STEP_S * np.arange(1, round(seconds / STEP_S) + 1)
    return np.stack([speed_mps * t, np.full_like(t, y_m), np.zeros_like(t)], 1)


def stopping(speed_mps: float, stop_m: float) -> np.ndarray:
    """(8, 3) poses braking evenly from ``speed_mps`` to rest after ``stop_m``."""
    t = STEP_S * np.arange(1, 9)
    brake_s = 2 * stop_m / speed_mps
    tt = np.minimum(t, brake_s)
    x = speed_mps * tt - speed_mps / (2 * brake_s) * tt**2
    return np.stack([x, 0 * t, 0 * t], 1)


def past_states(speed_mps: float) -> np.ndarray:
    """(14, STATE_SIZE) a steady past at ``speed_mps`` from -1.5 to -0.2 s."""
    t = np.round(np.arange(-1.5, -0.15, 0.1), 6)
    out = np.zeros((len(t), STATE_SIZE))
    out[:, 0], out[:, SPEED] = speed_mps * t, speed_mps
    return out


def scene(
    speed_mps: float = 10.0,
    human: np.ndarray | None = None,
    *,
    record_id: str = "r0",
    timestamp_us: int = 0,
    mask: np.ndarray | None = None,
    agents: list[tuple] = (),
    red: np.ndarray | None = None,
    stop_line=None,
    lights: bool = True,
    past: bool = True,
) -> NavsimScene:
    """The road scene with the ego at the origin at ``speed_mps``. ``agents``: (boxes (41, 5)
    x, y, yaw, length, width, speeds (41,), is_agent) each, present at every step; ``red``
    the red steps (none by default), ``lights`` False for a source that records none."""
    if red is None and lights:
        red = np.zeros(STEPS + 1, bool)
    lanes = [
        np.column_stack([np.linspace(-50, 150, 41), np.zeros(41)]),
        np.column_stack([np.linspace(150, -50, 41), np.full(41, 3.5)]),
    ]
    initial = np.zeros(STATE_SIZE)
    initial[SPEED] = speed_mps
    n = len(agents)
    boxes = np.array([a[0] for a in agents], np.float64).reshape(n, STEPS + 1, 5)
    speeds = np.array([a[1] for a in agents], np.float64).reshape(n, STEPS + 1)
    return NavsimScene(
        record_id=record_id,
        split="val",
        episode_id="scene",
        timestamp_us=timestamp_us,
        ego=EGO,
        wheelbase_m=WHEELBASE_M,
        initial=initial,
        human=straight(speed_mps) if human is None else human,
        past=past_states(speed_mps) if past else None,
        agents=boxes,
        present=np.ones((n, STEPS + 1), bool),
        agent_speed=speeds,
        is_agent=np.array([a[2] for a in agents], bool),
        track_ids=tuple(f"t{k}" for k in range(n)),
        lanes=lanes,
        lane_ids=np.array([1, 2], np.int64),
        lane_junction=np.zeros(2, bool),
        lane_on_route=np.array([True, False]),
        drivable_tiles=[((0.0, 0.0, 0.0), road_mask() if mask is None else mask, RES_M)],
        red=red,
        stop_line=stop_line,
    )


def parked(x_m: float, y_m: float = 0.0, *, is_agent: bool = True) -> tuple:
    """A still box of a car's size at (x_m, y_m) for the whole horizon."""
    box = np.tile([x_m, y_m, 0.0, 4.5, 1.9], (STEPS + 1, 1))
    return box, np.zeros(STEPS + 1), is_agent


def following(start_x_m: float, speed_mps: float, y_m: float = 0.0) -> tuple:
    """A car driving along x from ``start_x_m`` at ``speed_mps`` (centre of its box)."""
    t = 0.1 * np.arange(STEPS + 1)
    box = np.column_stack(
        [start_x_m + speed_mps * t, np.full_like(t, y_m), 0 * t, 4.5 + 0 * t, 1.9 + 0 * t]
    )
    return box, np.full(STEPS + 1, speed_mps), True


def later(sc: NavsimScene, record_id: str, dt_s: float = 0.5) -> NavsimScene:
    """The same scene as the record ``dt_s`` later (for the two-frame comfort)."""
    return replace(sc, record_id=record_id, timestamp_us=sc.timestamp_us + round(dt_s * 1e6))
