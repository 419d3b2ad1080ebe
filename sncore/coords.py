"""Coordinate transforms [paper eqs. 6-10]: world <-> global map, local window, intermediate goal.

The global map is anchored at the start pose: the start sits at the map centre and the map's
+x axis is the start heading (the paper's formulas omit this rotation; it is applied here).
Map cell (i, j) has map-frame coordinates (j res, i res); row = map y.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["world_to_map", "map_to_world", "heading_to_map", "window_origin", "intermediate_goal"]


def world_to_map(xy, start, cfg):
    """World positions xy[..., 2] (m) -> continuous map cells [..., 2] as (col, row)."""
    c, s = jnp.cos(start[2]), jnp.sin(start[2])
    d = xy - start[:2]
    mx = c * d[..., 0] + s * d[..., 1]
    my = -s * d[..., 0] + c * d[..., 1]
    half = cfg.map_cells // 2
    return jnp.stack([mx / cfg.resolution_m + half, my / cfg.resolution_m + half], axis=-1)


def map_to_world(cells, start, cfg):
    """Inverse of ``world_to_map``: map cells [..., 2] (col, row) -> world xy (m)."""
    half = cfg.map_cells // 2
    mx = (cells[..., 0] - half) * cfg.resolution_m
    my = (cells[..., 1] - half) * cfg.resolution_m
    c, s = jnp.cos(start[2]), jnp.sin(start[2])
    return jnp.stack([start[0] + c * mx - s * my, start[1] + s * mx + c * my], axis=-1)


def heading_to_map(theta, start):
    """World heading (rad) -> map-frame heading."""
    return theta - start[2]


def window_origin(agent_cell, cfg):
    """Top-left (row, col) int32 of the local window centred on the agent, kept inside the map."""
    w = cfg.window_cells
    r = jnp.round(agent_cell[1]).astype(jnp.int32) - w // 2
    c = jnp.round(agent_cell[0]).astype(jnp.int32) - w // 2
    hi = cfg.map_cells - w
    return jnp.clip(r, 0, hi), jnp.clip(c, 0, hi)


def intermediate_goal(agent_local, goal_local, size, use_intermediate):
    """Goal in window cells (col, row) [eq. 10].

    Inside the window the goal is kept. Outside, with ``use_intermediate``: a point at
    min(W, H) / 3 from the agent toward the goal; without: where the segment from the agent
    to the goal leaves the window (the goal's bearing kept). Either way within [3, size - 4].
    ``size`` is the window edge (cells).
    """
    lo, hi = 3.0, size - 4.0
    inside = jnp.all((goal_local >= 0) & (goal_local <= size - 1))
    d = goal_local - agent_local
    n = jnp.linalg.norm(d)
    mid = agent_local + d / jnp.maximum(n, 1e-6) * (size / 3.0)
    a = jnp.clip(agent_local, lo, hi)
    # largest s in [0, 1] with a + s d inside the box, per axis
    safe = jnp.where(jnp.abs(d) < 1e-9, 1e-9, d)
    s_ax = jnp.where(jnp.abs(d) < 1e-9, jnp.inf, jnp.where(d > 0, hi - a, lo - a) / safe)
    edge = a + jnp.clip(jnp.min(s_ax), 0.0, 1.0) * d
    out = jnp.where(use_intermediate, mid, edge)
    return jnp.clip(jnp.where(inside, goal_local, out), lo, hi)
