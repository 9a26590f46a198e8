"""Safety monitor and the differentiable collision penalty: roll an action out 1 s with the
kinematic bicycle model and sample the ego footprint on the occupancy / drivable rasters.

Raster convention as docs/map-raster.md: (N, N), row 0 ahead, column 0 left, pixel (r, c)
centre at x = R - (r + 1) res, y = R - (c + 1) res.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = ["collision_penalty", "rollout_footprint", "safety_check"]

# Footprint sample points in the ego frame (rear axle origin): a 4.5 x 1.9 m car.
_FOOT = torch.tensor([[x, y] for x in (-0.9, 0.5, 1.8, 3.1, 3.6) for y in (-0.95, 0.0, 0.95)])


def rollout_footprint(
    steer: torch.Tensor,
    speed_mps: torch.Tensor,
    wheelbase_m: float,
    horizon_s: float = 1.0,
    steps: int = 5,
) -> torch.Tensor:
    """(B, steps * 15, 2) footprint points (x, y ego frame at t = 0) along the rollout."""
    B = steer.shape[0]
    x = steer.new_zeros(B)
    y, yaw = x.clone(), x.clone()
    dt = horizon_s / steps
    foot = _FOOT.to(steer)
    pts = []
    for _ in range(steps):
        yaw = yaw + speed_mps * torch.tan(steer) / wheelbase_m * dt
        x = x + speed_mps * torch.cos(yaw) * dt
        y = y + speed_mps * torch.sin(yaw) * dt
        c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
        pts.append(
            torch.stack(
                [
                    x[:, None] + c * foot[:, 0] - s * foot[:, 1],
                    y[:, None] + s * foot[:, 0] + c * foot[:, 1],
                ],
                -1,
            )
        )
    return torch.cat(pts, 1)


def _sample(raster: torch.Tensor, pts: torch.Tensor, radius_m: float) -> torch.Tensor:
    """Bilinear samples (B, P) of (B, N, N) rasters at ego-frame points (B, P, 2)."""
    N = raster.shape[-1]
    res = 2 * radius_m / N
    col = (radius_m - pts[..., 1]) / res - 1.0
    row = (radius_m - pts[..., 0]) / res - 1.0
    grid = torch.stack([col / (N - 1) * 2 - 1, row / (N - 1) * 2 - 1], -1)[:, :, None]
    return F.grid_sample(raster[:, None].float(), grid, align_corners=True).squeeze(1).squeeze(-1)


def collision_penalty(
    action: torch.Tensor,
    occupancy: torch.Tensor,
    v_max_mps: float,
    wheelbase_m: float,
    radius_m: float = 25.0,
) -> torch.Tensor:
    """Mean occupancy (agent plane) under the rolled-out footprint: differentiable, (B,)."""
    pts = rollout_footprint(action[:, 0], action[:, 1].clamp(0, 1) * v_max_mps, wheelbase_m)
    return _sample(occupancy[:, 0], pts, radius_m).mean(1)


def safety_check(
    action: torch.Tensor,
    occupancy: torch.Tensor,
    drivable: torch.Tensor,
    v_max_mps: float,
    wheelbase_m: float,
    radius_m: float = 25.0,
) -> torch.Tensor:
    """(B,) bool: the 1 s rollout touches an occupied cell or leaves the drivable area."""
    pts = rollout_footprint(action[:, 0], action[:, 1].clamp(0, 1) * v_max_mps, wheelbase_m)
    occ = _sample(occupancy.float().amax(1), pts, radius_m)
    on_road = _sample(drivable, pts, radius_m)
    return (occ > 0.5).any(1) | (on_road < 0.5).any(1)
