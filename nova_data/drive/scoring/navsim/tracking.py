"""A planned trajectory as NAVSIM drives it before scoring: resampled at 10 Hz, tracked by
an LQR controller and propagated by a kinematic bicycle (shared/reference/navsim-epdms.md
section 2; NAVSIM's pdm_simulator, batch_lqr and batch_kinematic_bicycle, themselves from
nuPlan).

Everything is in the record's ego frame at t = 0 (rear axle at the origin, x forward, y
left, m; yaw in rad). A plan is (T, 3) poses at ``step_s`` spacing (T * step_s >= 4 s);
:func:`simulate` returns (B, 41, STATE_SIZE) states at 0.0, 0.1, ..., 4.0 s, columns
:data:`STATE` (rear-axle pose, speed, acceleration, steering angle and its rate, yaw rate
and yaw acceleration). Batched over plans: each row of a batch is independent.

The arithmetic follows NAVSIM's: the reference's velocity and curvature profiles are
least-squares fits with jerk and curvature-rate penalties; each 0.1 s step solves a
one-step longitudinal LQR (speed 1 s ahead) and a lateral LQR over a 10-step linearised
horizon (lateral error, heading error, steering angle), or a proportional stop below
0.2 m/s; the bicycle low-pass filters acceleration (0.2 s) and steering (0.05 s) and
integrates by Euler.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["HORIZON_S", "SIM_DT_S", "STATE", "STATE_SIZE", "TrackerParams", "reference", "simulate"]

SIM_DT_S = 0.1
HORIZON_S = 4.0
STEPS = round(HORIZON_S / SIM_DT_S)  # 40 steps, 41 states
STATE = ("x", "y", "yaw", "speed", "accel", "steer", "steer_rate", "yaw_rate", "yaw_accel")
STATE_SIZE = len(STATE)
X, Y, YAW, SPEED, ACCEL, STEER, STEER_RATE, YAW_RATE, YAW_ACCEL = range(STATE_SIZE)


@dataclass(frozen=True)
class TrackerParams:
    """NAVSIM's defaults (its LQR and bicycle configs); ``wheelbase_m`` is the ego's."""

    wheelbase_m: float
    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    tracking_horizon: int = 10
    jerk_penalty: float = 1e-4
    curvature_rate_penalty: float = 1e-2
    stopping_gain: float = 0.5
    stopping_speed_mps: float = 0.2
    max_steer_rad: float = np.pi / 3
    accel_time_constant_s: float = 0.2
    steer_time_constant_s: float = 0.05


def _wrap(angle: NDArray) -> NDArray:
    return np.arctan2(np.sin(angle), np.cos(angle))


def reference(plans: NDArray, step_s: float) -> NDArray[np.float64]:
    """(B, 41, 3) poses at 0.1 s of (B, T, 3) plans (the origin put before their first
    step; positions and unwrapped headings interpolated linearly)."""
    plans = np.asarray(plans, np.float64)
    b, t = plans.shape[:2]
    if t * step_s < HORIZON_S - 1e-9:
        raise ValueError(f"a plan of {t} steps at {step_s} s does not reach {HORIZON_S} s")
    times = step_s * np.arange(t + 1)
    want = SIM_DT_S * np.arange(STEPS + 1)
    poses = np.concatenate([np.zeros((b, 1, 3)), plans[:, :, :3]], axis=1)
    poses[..., 2] = np.unwrap(poses[..., 2], axis=1)
    out = np.empty((b, STEPS + 1, 3))
    for k in range(3):
        out[..., k] = np.stack([np.interp(want, times, row) for row in poses[..., k]])
    return out


def _profiles(ref: NDArray, p: TrackerParams) -> tuple[NDArray, NDArray]:
    """(B, M) speed and curvature profiles of (B, M + 1, 3) reference poses: the
    regularised least-squares fits of nuPlan's tracker (speed from the displacements along
    each pose's heading, a jerk penalty on the accelerations; curvature from the heading
    changes at those speeds, a penalty on the curvature rate)."""
    dt = SIM_DT_S
    d = np.diff(ref, axis=1)
    dxy, dh = d[..., :2], _wrap(d[..., 2])
    b, m = dh.shape
    heading = ref[:, :-1, 2]
    # displacement k = (v0 + dt sum_{j<k} a_j) dt (cos h_k, sin h_k); unknowns v0, a_0..a_{m-2}
    lower = np.tril(np.ones((m, m - 1)), k=-1)  # row k, column j: a_j counts when j < k
    direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)  # (B, M, 2)
    a_mat = np.concatenate(
        [direction[..., None] * dt, direction[..., None] * dt**2 * lower[None, :, None, :]],
        axis=-1,
    ).reshape(b, 2 * m, m)
    diff = np.zeros((m - 2, m))
    diff[np.arange(m - 2), np.arange(1, m - 1)] = -1.0
    diff[np.arange(m - 2), np.arange(2, m)] = 1.0
    penalty = p.jerk_penalty * diff.T @ diff
    lhs = np.linalg.pinv(np.einsum("bki,bkj->bij", a_mat, a_mat) + penalty)
    sol = np.einsum("bij,bkj,bk->bi", lhs, a_mat, dxy.reshape(b, 2 * m))
    speed = sol[:, :1] + np.concatenate([np.zeros((b, 1)), np.cumsum(sol[:, 1:] * dt, axis=1)], 1)
    # heading change k = speed_k * dt * (kappa0 + dt * sum_{j<k} rate_j): unknowns kappa0, rate_0..
    c_mat = np.tril(np.ones((m, m)))[None].repeat(b, axis=0)
    c_mat[:, :, 0] = speed * dt
    c_mat[:, 1:, 1:] *= (speed[:, 1:] * dt**2)[:, :, None]
    reg = p.curvature_rate_penalty * np.eye(m)
    reg[0, 0] = 1e-10  # a start at rest leaves the initial curvature free otherwise
    lhs = np.linalg.pinv(np.einsum("bki,bkj->bij", c_mat, c_mat) + reg)
    sol = np.einsum("bij,bkj,bk->bi", lhs, c_mat, dh)
    curvature = sol[:, :1] + np.concatenate(
        [np.zeros((b, 1)), np.cumsum(sol[:, 1:] * dt, axis=1)], 1
    )
    return speed, curvature


def _lateral_command(
    lateral: NDArray, speeds: NDArray, curvatures: NDArray, p: TrackerParams
) -> NDArray[np.float64]:
    """(B,) steering-rate command of the lateral LQR from (B, 3) lateral states and (B, N)
    linearisation speeds and curvatures."""
    dt, n = SIM_DT_S, p.tracking_horizon
    b = len(lateral)
    a_acc = np.tile(np.eye(3), (b, 1, 1))
    b_acc = np.zeros((b, 3, 1))
    g_acc = np.zeros((b, 3))
    inp = np.array([[0.0], [0.0], [dt]])
    for k in range(n):
        step = np.tile(np.eye(3), (b, 1, 1))
        step[:, 0, 1] = speeds[:, k] * dt
        step[:, 1, 2] = speeds[:, k] * dt / p.wheelbase_m
        affine = np.zeros((b, 3))
        affine[:, 1] = -speeds[:, k] * curvatures[:, k] * dt
        a_acc = step @ a_acc
        b_acc = step @ b_acc + inp
        g_acc = np.einsum("bij,bj->bi", step, g_acc) + affine
    error = np.einsum("bij,bj->bi", a_acc, lateral) + g_acc
    error[:, 1:] = _wrap(error[:, 1:])
    q = np.diag(p.q_lateral)
    bt_q = np.einsum("bji,jk->bik", b_acc, q)  # (B, 1, 3)
    gain = -1.0 / (np.einsum("bij,bji->b", bt_q, b_acc) + p.r_lateral)
    return gain * np.einsum("bij,bj->b", bt_q, error)


def _commands(
    state: NDArray, ref: NDArray, speed: NDArray, curvature: NDArray, i: int, p: TrackerParams
) -> tuple[NDArray, NDArray]:
    """(B,) acceleration and steering-rate commands at step ``i`` from (B, STATE_SIZE)."""
    dt, n = SIM_DT_S, p.tracking_horizon
    m = speed.shape[1]
    target = min(i + n, m - 1)
    ref_speed = speed[:, target]
    horizon = np.repeat(curvature[:, target : target + 1], n, axis=1)
    horizon[:, : target - i] = curvature[:, i:target]
    stopping = (ref_speed <= p.stopping_speed_mps) & (state[:, SPEED] <= p.stopping_speed_mps)
    lon_b = n * dt
    accel = -(lon_b * p.q_longitudinal * (state[:, SPEED] - ref_speed)) / (
        lon_b * p.q_longitudinal * lon_b + p.r_longitudinal
    )
    accel = np.where(stopping, -p.stopping_gain * (state[:, SPEED] - ref_speed), accel)
    speeds = state[:, SPEED, None] + dt * accel[:, None] * np.arange(n)[None]
    h_ref = ref[:, i, 2]
    ex, ey = state[:, X] - ref[:, i, 0], state[:, Y] - ref[:, i, 1]
    lateral = np.stack(
        [-ex * np.sin(h_ref) + ey * np.cos(h_ref), _wrap(state[:, YAW] - h_ref), state[:, STEER]],
        axis=1,
    )
    steer_rate = _lateral_command(lateral, speeds, horizon, p)
    return accel, np.where(stopping, 0.0, steer_rate)


def _propagate(state: NDArray, accel_cmd: NDArray, rate_cmd: NDArray, p: TrackerParams) -> NDArray:
    """The (B, STATE_SIZE) states 0.1 s later (first-order command lag, Euler)."""
    dt = SIM_DT_S
    accel = state[:, ACCEL] + dt / (dt + p.accel_time_constant_s) * (accel_cmd - state[:, ACCEL])
    ideal = state[:, STEER] + dt * rate_cmd
    steer_lagged = state[:, STEER] + dt / (dt + p.steer_time_constant_s) * (ideal - state[:, STEER])
    rate = (steer_lagged - state[:, STEER]) / dt
    out = np.empty_like(state)
    v, yaw = state[:, SPEED], state[:, YAW]
    out[:, X] = state[:, X] + dt * v * np.cos(yaw)
    out[:, Y] = state[:, Y] + dt * v * np.sin(yaw)
    out[:, YAW] = _wrap(yaw + dt * v * np.tan(state[:, STEER]) / p.wheelbase_m)
    out[:, SPEED] = v + dt * accel
    out[:, STEER] = np.clip(state[:, STEER] + dt * rate, -p.max_steer_rad, p.max_steer_rad)
    out[:, ACCEL] = accel
    out[:, STEER_RATE] = rate
    out[:, YAW_RATE] = out[:, SPEED] * np.tan(out[:, STEER]) / p.wheelbase_m
    out[:, YAW_ACCEL] = (out[:, YAW_RATE] - state[:, YAW_RATE]) / dt
    return out


def simulate(
    plans: NDArray, step_s: float, initial: NDArray, params: TrackerParams
) -> NDArray[np.float64]:
    """(B, 41, STATE_SIZE) simulated states of (B, T, 3) plans from (B, STATE_SIZE) initial
    states (their pose is the origin: x, y, yaw 0)."""
    ref = reference(plans, step_s)
    speed, curvature = _profiles(ref, params)
    states = np.empty((len(ref), STEPS + 1, STATE_SIZE))
    states[:, 0] = initial
    for i in range(STEPS):
        accel, rate = _commands(states[:, i], ref, speed, curvature, i, params)
        states[:, i + 1] = _propagate(states[:, i], accel, rate, params)
    return states
