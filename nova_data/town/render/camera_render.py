"""Pinhole camera renderer with exact per-pixel depth (vectorised numpy + OpenCV).

The ground is the plane z = 0 textured with :class:`GroundTexture`; boxes (vehicles,
pedestrians, buildings) are drawn face by face into a z-buffer where each face's depth
comes from its plane equation, so the depth image is exact for the modelled geometry.
Camera frame: OpenCV (x right, y down, z forward); pixel (u, v) centre at integer (u, v).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from nova_data.geometry import SE3
from nova_data.town.render.texture import GRASS_RGB, GroundTexture
from nova_data.town.world.boxes import box_corners_3d

__all__ = ["CameraImage", "RenderBox", "render_camera"]

NEAR_M = 0.2
FAR_GROUND_M = 250.0
_FACES = ((0, 1, 2, 3), (4, 7, 6, 5), (0, 3, 7, 4), (1, 0, 4, 5), (2, 1, 5, 6), (3, 2, 6, 7))
_SUN = np.array([0.4, 0.3, 0.866])
_SHIFT = 4


@dataclass(frozen=True)
class RenderBox:
    """An upright box to draw: centre (3,) m world, size (l, w, h) m, yaw rad, RGB, id >= 0."""

    center: tuple[float, float, float]
    size_lwh: tuple[float, float, float]
    yaw_rad: float
    rgb: tuple[int, int, int]
    instance: int


@dataclass(frozen=True)
class CameraImage:
    """rgb (H, W, 3) uint8; depth_m (H, W) float32 camera z, 0 = no surface (sky);
    instance (H, W) int32 box id per pixel, -1 = ground or sky."""

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    instance: NDArray[np.int32]


_RAY_CACHE: dict[tuple, NDArray[np.float64]] = {}


def _pixel_rays(K: NDArray[np.float64], width: int, height: int) -> NDArray[np.float64]:
    """(H, W, 3) camera-frame rays with z = 1 through each pixel centre (cached, read-only)."""
    key = (width, height, *np.asarray(K, dtype=np.float64).ravel().tolist())
    if key not in _RAY_CACHE:
        if len(_RAY_CACHE) > 8:
            _RAY_CACHE.clear()
        u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
        rays.setflags(write=False)
        _RAY_CACHE[key] = rays
    return _RAY_CACHE[key]


def render_camera(
    K: NDArray[np.float64],
    size_wh: tuple[int, int],
    world_from_camera: SE3,
    texture: GroundTexture,
    boxes: list[RenderBox],
) -> CameraImage:
    """Render the town seen by a pinhole camera ``K`` (3, 3) at ``world_from_camera``."""
    width, height = size_wh
    rays = _pixel_rays(K, width, height)
    R, C = world_from_camera.rotation, world_from_camera.translation
    # World-frame ray components (camera z = 1): only z and the horizontal length are needed.
    dz = rays @ R[2]
    dx, dy = rays @ R[0], rays @ R[1]
    with np.errstate(divide="ignore"):
        t_ground = np.where(dz < -1e-9, -C[2] / dz, np.inf)
    on_ground = t_ground * np.hypot(dx, dy) < FAR_GROUND_M
    t_safe = np.where(on_ground, t_ground, 0.0)
    col, row = texture.pixel_coords(C[0] + t_safe * dx, C[1] + t_safe * dy)
    ground_rgb = cv2.remap(
        texture.rgb,
        col,
        row,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=GRASS_RGB,
    )
    elev = dz / np.sqrt(dx * dx + dy * dy + dz * dz)
    rgb = _SKY_LUT[np.clip((elev * 2.5 * 255).astype(np.int32), 0, 255)]  # a new array
    np.copyto(rgb, ground_rgb, where=on_ground[..., None])
    instance = np.full((height, width), -1, np.int32)
    camera_from_world = world_from_camera.inverse()
    zbuf = np.where(on_ground, t_ground, np.inf)
    in_view = _may_be_in_view(boxes, camera_from_world, K, width, height)
    for box, keep in zip(boxes, in_view):
        if keep:
            _draw_box(box, camera_from_world, K, rays, zbuf, rgb, instance)
    zbuf[~np.isfinite(zbuf)] = 0.0  # no surface (sky)
    depth = zbuf.astype(np.float32)
    return CameraImage(np.ascontiguousarray(rgb, dtype=np.uint8), depth, instance)


def _may_be_in_view(
    boxes: list[RenderBox], camera_from_world: SE3, K, width: int, height: int
) -> NDArray[np.bool_]:
    """(B,) False where a box cannot cover a pixel: its bounding sphere lies wholly in
    front of the near plane and wholly beyond one image edge (u < -1, u > W, v < -1 or
    v > H), or wholly behind the near plane. Such a box draws nothing in :func:`_draw_box`
    either (every face's pixel box is empty), so skipping it changes no pixel; the 1e-6 m
    margin keeps the cull on the safe side of rounding. Most of a town's boxes are out
    of view, and this test is one vectorised pass instead of a Python loop over faces.
    """
    if not boxes:
        return np.zeros(0, bool)
    centres = camera_from_world.apply(np.array([b.center for b in boxes], dtype=np.float64))
    radius = 0.5 * np.linalg.norm(np.array([b.size_lwh for b in boxes], np.float64), axis=1)
    radius = radius + 1e-6
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    # Side planes through the camera centre: n . p < 0 <=> the pixel lies beyond an edge
    # (for points in front of the camera).
    planes = np.array(
        [
            [fx, 0.0, cx + 1.0],  # u < -1
            [-fx, 0.0, width - cx],  # u > W
            [0.0, fy, cy + 1.0],  # v < -1
            [0.0, -fy, height - cy],  # v > H
        ]
    )
    planes /= np.linalg.norm(planes, axis=1, keepdims=True)
    beyond_edge = ((centres @ planes.T) < -radius[:, None]).any(1)
    in_front = centres[:, 2] - radius >= NEAR_M
    behind = centres[:, 2] + radius < NEAR_M
    return ~((in_front & beyond_edge) | behind)


def _sky_lut() -> NDArray[np.uint8]:
    t = np.linspace(0.0, 1.0, 256)[:, None]
    horizon, zenith = np.array([200, 214, 230.0]), np.array([92, 140, 205.0])
    return ((1 - t) * horizon + t * zenith).astype(np.uint8)


_SKY_LUT = _sky_lut()


def _cross3(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """a x b of two (3,) vectors: the products and differences np.cross forms, without
    its per-call axis handling (a box face is drawn thousands of times per second)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _clip_near(poly: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sutherland-Hodgman clip of a camera-frame polygon (K, 3) to z >= NEAR_M."""
    out = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        ina, inb = a[2] >= NEAR_M, b[2] >= NEAR_M
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out)


def _draw_box(box, camera_from_world: SE3, K, rays, zbuf, rgb, instance) -> None:
    height, width = zbuf.shape
    corners_w = box_corners_3d(box.center, box.size_lwh, box.yaw_rad)
    corners = camera_from_world.apply(corners_w)
    if corners[:, 2].max() < NEAR_M or np.linalg.norm(corners.mean(0)) > FAR_GROUND_M:
        return
    cam_centre_w = camera_from_world.inverse().translation
    centre_w = np.asarray(box.center, dtype=np.float64)
    for face in _FACES:
        pts_w = corners_w[list(face)]
        normal = _cross3(pts_w[1] - pts_w[0], pts_w[2] - pts_w[0])
        normal /= np.linalg.norm(normal)
        if normal @ (pts_w.mean(0) - centre_w) < 0:
            normal = -normal  # outward
        if normal @ (cam_centre_w - pts_w[0]) <= 0:
            continue  # back face
        poly = _clip_near(corners[list(face)])
        if len(poly) < 3:
            continue
        uv = poly[:, :2] / poly[:, 2:3] * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
        u0, v0 = np.floor(uv.min(0)).astype(int)
        u1, v1 = np.ceil(uv.max(0)).astype(int)
        u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, width - 1), min(v1, height - 1)
        if u0 > u1 or v0 > v1:
            continue
        mask = np.zeros((v1 - v0 + 1, u1 - u0 + 1), np.uint8)
        pts = np.round((uv - [u0, v0]) * (1 << _SHIFT)).astype(np.int32)
        cv2.fillConvexPoly(mask, pts, 1, cv2.LINE_8, _SHIFT)
        n_c = camera_from_world.rotation @ normal
        d_c = n_c @ poly[0]
        roi_rays = rays[v0 : v1 + 1, u0 : u1 + 1]
        denom = roi_rays @ n_c
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(denom < -1e-12, d_c / denom, np.inf)
        roi_z = zbuf[v0 : v1 + 1, u0 : u1 + 1]
        win = (mask > 0) & (z > 0) & (z < roi_z)
        if not win.any():
            continue
        roi_z[win] = z[win]
        shade = 0.55 + 0.45 * max(0.0, float(normal @ _SUN))
        # Cast once to the uint8 a float assignment would truncate to (shade <= 1), and
        # write through a mask: the same pixels, without a per-pixel float cast.
        colour = (np.array(box.rgb, np.float64) * shade).astype(np.uint8)
        np.copyto(rgb[v0 : v1 + 1, u0 : u1 + 1], colour, where=win[..., None])
        instance[v0 : v1 + 1, u0 : u1 + 1][win] = box.instance
