"""Planner and action choice: inflate, dilate the goal, Eikonal field, short-term goal, action.

All in local-window cells, positions as (col, row). The traversable map is
not dilate(obstacles, disk(dilation)); the robot's own 3 x 3 cells are kept traversable so
that an obstacle stamped over it does not cut it off; the goal cells (a disk of
goal_dilation) are the sources, moved out onto the nearest traversable cells when the goal's
own cell is blocked.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from sncore.eikonal import UNREACHABLE, distance_field

__all__ = ["dilate", "disk_mask", "traversable", "around_cost", "short_term_goal", "choose_action", "trace_path"]

from sncore.actions import FORWARD, LEFT, RIGHT, STOP  # noqa: F401  (re-exported: the planner's actions)


def _nearest_sq(mask, half: int):
    """float32[H, W]: the squared distance (cells^2) from each cell to the nearest True cell of
    bool[H, W] ``mask`` within the (2 half + 1)^2 square around it (the cell itself included),
    2 half^2 + 1 where there is none. Separable, so exact: a row pass takes min dx^2 over the row's
    offsets, a column pass min dy^2 + that; 2 (2 half + 1) shifted minima in all (small
    integers: no rounding)."""
    H, W = mask.shape
    none = np.float32(2 * half * half + 1)
    p = jnp.pad(jnp.where(mask, np.float32(0.0), none), ((0, 0), (half, half)), constant_values=none)
    row = jnp.full((H, W), none)
    for dx in range(-half, half + 1):
        row = jnp.minimum(row, p[:, half + dx:half + dx + W] + np.float32(dx * dx))
    q = jnp.pad(row, ((half, half), (0, 0)), constant_values=none)
    d2 = jnp.full((H, W), none)
    for dy in range(-half, half + 1):
        d2 = jnp.minimum(d2, q[half + dy:half + dy + H] + np.float32(dy * dy))
    return jnp.minimum(d2, none)


def dilate(mask, radius, max_r: int):
    """Binary dilation of bool[H, W] by a disk of (traced) radius <= max_r cells."""
    out = mask
    H, W = mask.shape
    p = jnp.pad(mask, max_r)
    for dy in range(-max_r, max_r + 1):
        for dx in range(-max_r, max_r + 1):
            if (dy, dx) == (0, 0) or dy * dy + dx * dx > max_r * max_r:
                continue
            use = dy * dy + dx * dx <= radius * radius
            shifted = p[max_r + dy:max_r + dy + H, max_r + dx:max_r + dx + W]
            out = out | (shifted & use)
    return out


def disk_mask(shape, centre, radius):
    """bool[H, W]: cells within ``radius`` cells of centre (col, row)."""
    yy, xx = jnp.mgrid[:shape[0], :shape[1]]
    return (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= radius ** 2


def traversable(obstacles, agent, goal, dilation, goal_dilation, max_r: int):
    """(free, source) bool[H, W] for the Eikonal solve.

    The sources are the traversable cells within ``goal_dilation`` cells of the goal, measured
    beyond the traversable cell nearest it: d <= d_min + goal_dilation. With the goal's own cell
    traversable (d_min = 0) that is the disk of ``goal_dilation`` cells; with the goal inside the
    inflated obstacles (an intermediate goal placed on a wall, say) the disk moves out by d_min,
    onto the free cells nearest the goal (the released planner finds no path there and stops).
    """
    H, W = obstacles.shape
    yy, xx = jnp.mgrid[:H, :W]
    free = ~dilate(obstacles, dilation, max_r)
    near_agent = (jnp.abs(yy - jnp.round(agent[1])) <= 1) & (jnp.abs(xx - jnp.round(agent[0])) <= 1)
    free = free | near_agent
    g = jnp.round(goal)
    d = jnp.sqrt((xx - g[0]) ** 2 + (yy - g[1]) ** 2)
    d_min = jnp.min(jnp.where(free, d, jnp.inf))
    source = free & (d <= d_min + goal_dilation)
    return free, source


AROUND_HALF_CELLS = 4  # the released band: a 9 x 9 dilation of the obstacles


def around_cost(free, half: int = AROUND_HALF_CELLS):
    """The released planner's extra cost next to obstacles (cells), to add to the distance field.

    Band = traversable cells within a (2 half + 1)^2 square of a blocked cell; d = Euclidean
    distance (cells) from a band cell to the nearest blocked cell of that square; the cost is
    max(d over the band) - d in the band, 0 elsewhere: highest against the obstacles, falling to 0
    at the band's outer edge. free bool[H, W] -> float32[H, W].
    """
    d2 = _nearest_sq(~free, half)
    band = free & (d2 <= 2 * half * half)
    d = jnp.sqrt(d2)  # (float32 sqrt of an integer up to 2 half^2 + 1: the hypot of its offsets, rounded)
    dmax = jnp.max(jnp.where(band, d, 0.0))
    return jnp.where(band, dmax - d, 0.0).astype(jnp.float32)


@functools.lru_cache(maxsize=8)
def _ring(inner: float, outer: float):
    r = int(np.ceil(outer))
    d = np.arange(-r, r + 1)
    dy, dx = np.meshgrid(d, d, indexing="ij")
    dist = np.hypot(dy, dx)
    keep = (dist >= inner) & (dist <= outer)
    return dy[keep].astype(np.int32), dx[keep].astype(np.int32), dist[keep].astype(np.float32)


def snap_to_reachable(free, agent, goal, goal_dilation, enabled):
    """Sources for a goal the agent cannot reach: the cells reachable from the agent that are
    nearest the goal (within goal_dilation of the nearest). Solves only where ``enabled``."""
    H, W = free.shape
    yy, xx = jnp.mgrid[:H, :W]
    a = jnp.round(agent)
    seed = (yy == a[1]) & (xx == a[0])
    reach = distance_field(free, seed, enabled=enabled) < 0.5 * UNREACHABLE
    g = jnp.round(goal)
    d = jnp.sqrt((xx - g[0]) ** 2 + (yy - g[1]) ** 2)
    d_min = jnp.min(jnp.where(reach, d, jnp.inf))
    return reach & (d <= d_min + goal_dilation)


def short_term_goal(field, agent, inner: float, outer: float):
    """Lowest field cell on the ring inner..outer cells around the agent, skipping leaks.

    A ring cell whose value drops by more than 1.5x its distance from the agent is reached
    through a wall too thin for the grid (a leak) and is discarded. Returns (stg (col, row)
    float, ok: the agent has a path and some ring cell is usable).
    """
    H, W = field.shape
    dy, dx, dist = (jnp.asarray(a) for a in _ring(inner, outer))
    ar, ac = jnp.round(agent[1]).astype(jnp.int32), jnp.round(agent[0]).astype(jnp.int32)
    here = field[jnp.clip(ar, 0, H - 1), jnp.clip(ac, 0, W - 1)]
    r, c = ar + dy, ac + dx
    inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
    v = field[jnp.clip(r, 0, H - 1), jnp.clip(c, 0, W - 1)]
    leak = (here - v) > 1.5 * dist
    usable = inside & ~leak & (v < 0.5 * UNREACHABLE)
    k = jnp.argmin(jnp.where(usable, v, jnp.inf))
    stg = jnp.stack([c[k], r[k]]).astype(jnp.float32)
    return stg, (here < 0.5 * UNREACHABLE) & jnp.any(usable)


def _bearing_error(agent, heading, target):
    """The bearing of ``target`` from ``agent`` (cells) less ``heading`` (rad), in [-pi, pi)."""
    ang = jnp.arctan2(target[1] - agent[1], target[0] - agent[0])
    return (ang - heading + jnp.pi) % (2 * jnp.pi) - jnp.pi


def choose_action(agent, heading, target, at_goal, has_path, turn_deg: float = 15.0):
    """Turn toward ``target`` (cells, same frame as agent) unless within turn_deg; stop at the
    goal or without a path. heading in the same frame (rad)."""
    err = _bearing_error(agent, heading, target)
    tol = jnp.deg2rad(turn_deg)
    a = jnp.where(jnp.abs(err) <= tol, FORWARD, jnp.where(err > 0, LEFT, RIGHT))
    return jnp.where(at_goal | ~has_path, STOP, a).astype(jnp.int32)


def turn_side(agent, heading, target):
    """The turn toward ``target`` (cells, same frame as agent): LEFT when it lies to the left of
    ``heading`` (rad), else RIGHT (straight ahead or behind included)."""
    return jnp.where(_bearing_error(agent, heading, target) > 0, LEFT, RIGHT).astype(jnp.int32)


def trace_path(field, agent, n: int = 40):
    """Steepest 8-neighbour descent from the agent: [n, 2] cells (col, row), for drawing."""
    H, W = field.shape
    dr, dc = jnp.meshgrid(jnp.arange(-1, 2), jnp.arange(-1, 2), indexing="ij")

    def body(rc, _):
        r, c = rc
        rr, cc = jnp.clip(r + dr, 0, H - 1).ravel(), jnp.clip(c + dc, 0, W - 1).ravel()
        k = jnp.argmin(field[rr, cc])
        nxt = (rr[k], cc[k])
        return nxt, jnp.stack([nxt[1], nxt[0]])

    start = (jnp.round(agent[1]).astype(jnp.int32), jnp.round(agent[0]).astype(jnp.int32))
    _, path = jax.lax.scan(body, start, None, length=n)
    return path
