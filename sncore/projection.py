"""Static map from depth [paper eqs. 1-5]: back-project, lift, place in the map, voxel band.

Camera frame: x right, y down, z forward (z-depth). The point of pixel (u, v) with depth D is
D ((u - c_x)/f, (v - c_y)/f, 1) [eq. 1]; tilting the camera down by tau and lifting it by
the camera height gives robot-frame (forward, left, up) [eq. 2]; the robot pose and the
start-anchored map frame place it on the map [eq. 3]. A 2-D cell is an obstacle if any
point's height lies in [z_min, cam_height + z_max_extra] (the voxel sum of eq. 5, clamped to
[0, 1]); cells whose only points are on the floor (height < z_min) were seen free.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from sncore.coords import world_to_map

__all__ = ["depth_to_points", "project_depth", "update_static_map", "merge_frame"]


def depth_to_points(depth, pose, cfg):
    """Depth float32[h, w] (m) and world pose [3] -> world points [h*w, 3] (x, y, z) and valid [h*w]."""
    f = cfg.focal_px
    cx, cy = (cfg.cam_width - 1) / 2.0, (cfg.cam_height - 1) / 2.0
    tau = math.radians(cfg.cam_tilt_deg)
    u = (np.arange(cfg.cam_width) - cx) / f
    v = (np.arange(cfg.cam_height) - cy) / f
    x, y = np.meshgrid(u, v)  # [h, w] static
    z = depth
    fwd = z * (math.cos(tau) - y * math.sin(tau))  # R_x(tau) of eq. 2: a row below the axis looks nearer
    left = -z * x
    up = cfg.cam_height_m + z * (-math.sin(tau) - y * math.cos(tau))
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    wx = pose[0] + c * fwd - s * left
    wy = pose[1] + s * fwd + c * left
    valid = (depth >= cfg.depth_min_m) & (depth <= cfg.depth_max_m)
    return jnp.stack([wx.ravel(), wy.ravel(), up.ravel()], -1), valid.ravel()


def _reach_cells(cfg) -> int:
    """Largest horizontal distance (cells) of a point within depth_max of the camera."""
    f = cfg.focal_px
    corner = math.hypot(cfg.cam_width / 2.0 / f, cfg.cam_height / 2.0 / f)
    return int(math.ceil(cfg.depth_max_m * math.sqrt(1.0 + corner * corner) / cfg.resolution_m)) + 2


def patch_cells(cfg) -> int:
    """Edge of the square patch around the robot that holds every projected point."""
    return min(cfg.map_cells, 2 * _reach_cells(cfg) + 4)


def project_depth(depth, pose, start, cfg, origin=(0, 0), size=None):
    """Obstacle and floor hits of one depth image: (obst, floor) bool[size, size] on the map
    patch whose top-left cell is ``origin`` (row, col) (default: the whole global map)."""
    pts, valid = depth_to_points(depth, pose, cfg)
    cell = jnp.round(world_to_map(pts[:, :2], start, cfg)).astype(jnp.int32)
    M = cfg.map_cells if size is None else size
    cell = cell - jnp.stack([origin[1], origin[0]])
    inside = valid & jnp.all((cell >= 0) & (cell < M), axis=-1)
    z_max = cfg.cam_height_m + cfg.z_max_extra_m
    is_obst = inside & (pts[:, 2] >= cfg.z_min_m) & (pts[:, 2] <= z_max)
    is_floor = inside & (pts[:, 2] < cfg.z_min_m)
    r = jnp.where(inside, cell[:, 1], 0)
    c = jnp.where(inside, cell[:, 0], 0)
    obst = jnp.zeros((M, M), bool).at[r, c].max(is_obst)
    floor = jnp.zeros((M, M), bool).at[r, c].max(is_floor)
    return obst, floor


def _maxpool3(x):
    """3 x 3 binary dilation (the released code's max-pool) of bool[P, P], zero-padded."""
    p = jnp.pad(x, 1)
    P = x.shape[0]
    out = x
    for dr in range(3):
        for dc in range(3):
            out = out | p[dr:dr + P, dc:dc + P]
    return out


def update_static_map(static, depth, pose, start, cfg, released_clearing=False):
    """Merge one frame into the static map bool[M, M]: add obstacles (element-wise max), and
    clear cells seen as floor only, so humans seen in depth do not stay as obstacles.

    ``released_clearing`` (traced bool): the released program's rule instead: clear the cells
    this frame explored (any point) that no obstacle point of this frame lies within one cell
    of (explored - maxpool3x3(obstacle) > 0.8); it keeps the old value next to a fresh hit.

    Only the patch around the robot that the camera can reach is touched (same result as
    the whole map, at a cost independent of the map's size)."""
    P = patch_cells(cfg)
    agent = jnp.round(world_to_map(pose[:2], start, cfg)).astype(jnp.int32)
    hi = cfg.map_cells - P
    r0 = jnp.clip(agent[1] - P // 2, 0, hi)
    c0 = jnp.clip(agent[0] - P // 2, 0, hi)
    obst, floor = project_depth(depth, pose, start, cfg, (r0, c0), P)
    old = jax.lax.dynamic_slice(static, (r0, c0), (P, P))
    return jax.lax.dynamic_update_slice(static, merge_frame(old, obst, floor, released_clearing), (r0, c0))


def merge_frame(old, obst, floor, released_clearing=False):
    """One frame's obstacle and floor hits (bool[P, P]) merged into the map patch ``old``:
    obstacles added; cleared: the cells seen as floor only (snmap), or with
    ``released_clearing`` the cells hit at all whose 3 x 3 neighbourhood has no obstacle hit."""
    clear = jnp.where(released_clearing, (floor | obst) & ~_maxpool3(obst), floor & ~obst)
    return (old | obst) & ~clear
