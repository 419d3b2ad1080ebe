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

import jax.numpy as jnp
import numpy as np

from sncore.coords import world_to_map

__all__ = ["depth_to_points", "project_depth", "update_static_map"]


def depth_to_points(depth, pose, cfg):
    """Depth float32[h, w] (m) and world pose [3] -> world points [h*w, 3] (x, y, z) and valid [h*w]."""
    f = cfg.focal_px
    cx, cy = (cfg.cam_width - 1) / 2.0, (cfg.cam_height - 1) / 2.0
    tau = math.radians(cfg.cam_tilt_deg)
    u = (np.arange(cfg.cam_width) - cx) / f
    v = (np.arange(cfg.cam_height) - cy) / f
    x, y = np.meshgrid(u, v)  # [h, w] static
    z = depth
    fwd = z * (math.cos(tau) + y * math.sin(tau))
    left = -z * x
    up = cfg.cam_height_m + z * (-math.sin(tau) - y * math.cos(tau))
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    wx = pose[0] + c * fwd - s * left
    wy = pose[1] + s * fwd + c * left
    valid = (depth >= cfg.depth_min_m) & (depth <= cfg.depth_max_m)
    return jnp.stack([wx.ravel(), wy.ravel(), up.ravel()], -1), valid.ravel()


def project_depth(depth, pose, start, cfg):
    """Obstacle and floor hits of one depth image on the global map: (obst, floor) bool[M, M]."""
    pts, valid = depth_to_points(depth, pose, cfg)
    cell = jnp.round(world_to_map(pts[:, :2], start, cfg)).astype(jnp.int32)
    M = cfg.map_cells
    inside = valid & jnp.all((cell >= 0) & (cell < M), axis=-1)
    z_max = cfg.cam_height_m + cfg.z_max_extra_m
    is_obst = inside & (pts[:, 2] >= cfg.z_min_m) & (pts[:, 2] <= z_max)
    is_floor = inside & (pts[:, 2] < cfg.z_min_m)
    r = jnp.where(inside, cell[:, 1], 0)
    c = jnp.where(inside, cell[:, 0], 0)
    obst = jnp.zeros((M, M), bool).at[r, c].max(is_obst)
    floor = jnp.zeros((M, M), bool).at[r, c].max(is_floor)
    return obst, floor


def update_static_map(static, depth, pose, start, cfg):
    """Merge one frame into the static map bool[M, M]: add obstacles (element-wise max), and
    clear cells seen as floor only, so humans seen in depth do not stay as obstacles."""
    obst, floor = project_depth(depth, pose, start, cfg)
    return (static | obst) & ~(floor & ~obst)
