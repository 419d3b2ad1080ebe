"""The next-step safety layer of SocialNav-Map+: keep clear of where the humans are about to be.

The planner treats predicted footprints as obstacles for the path, but the robot can only turn in
place or step forward, and a human who walks into a robot turning in place in its path is a
collision the path never shows. Here each candidate action (forward, left, right) puts the robot
somewhere for the next steps (forward: one step ahead, then staying; a turn: where it is); each
observed human walks on at its observed velocity (the constant-velocity model: its mean observed
displacement per step over its last ``window`` steps, by default the last one). A human observed slower than a minimum speed
can be left to the planner (``walking``; by default every human is judged). When the planner's
action comes closer than ``safe_m`` to a judged human within ``steps`` steps, the action with the
most clearance is taken instead (the planner's on a tie). A forward step into a static obstacle is not a
candidate (but the planner's own forward step is judged by the humans alone: the layer never acts
where no human is near). Stop is never overridden (it ends the episode at the goal).

World frame, metres and steps throughout.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from sncore.actions import FORWARD, LEFT, RIGHT, STOP

__all__ = ["constant_velocity", "clearances", "safe_action", "static_clear", "walking"]


def constant_velocity(hist_xy, hist_valid, window=1):
    """Per human the mean observed displacement per step (m) over the last ``window`` steps
    (traced, 1 .. n - 1): [N, 2]. Over one step when the observation ``window`` steps back is
    missing, 0 without two consecutive observations. hist_xy [N, n, 2], hist_valid bool[N, n],
    oldest first. Over an even window a human stepping back and forth in place reads as
    standing, not as walking at its step; a walker at a constant velocity reads the same over any
    window. (At window 1: the velocity ``prediction.velocity_prediction`` extrapolates at
    lag decay 0.)"""
    n = hist_xy.shape[1]
    w = jnp.clip(jnp.asarray(window).astype(jnp.int32), 1, n - 1)
    back = jnp.take(hist_xy, n - 1 - w, axis=1)
    long_ok = hist_valid[:, -1] & jnp.take(hist_valid, n - 1 - w, axis=1)
    one_ok = hist_valid[:, -1] & hist_valid[:, -2]
    v_long = (hist_xy[:, -1] - back) / w.astype(jnp.float32)
    return jnp.where(long_ok[:, None], v_long, jnp.where(one_ok[:, None], hist_xy[:, -1] - hist_xy[:, -2], 0.0))


def walking(valid, velocity, min_speed):
    """The humans the layer judges: valid (bool[N]) and observed moving at ``min_speed`` m/step or
    more (velocity [N, 2] from ``constant_velocity``; min_speed 0: every valid human). One left
    out is the planner's: its map holds it as an obstacle."""
    return valid & (jnp.sum(velocity * velocity, axis=-1) >= min_speed * min_speed)


def clearances(pose, forward_m, humans_xy, humans_v, valid, steps, horizon: int):
    """Smallest distance (m) from the robot to any valid human over steps k = 1..horizon with
    k <= ``steps`` (traced), for the candidates [FORWARD, LEFT, RIGHT]: float32[3] (inf when no
    human counts). pose [3] (x, y, heading), humans_xy / humans_v [N, 2], valid bool[N]."""
    k = jnp.arange(1, horizon + 1, dtype=jnp.float32)
    ahead = pose[:2] + forward_m * jnp.array([jnp.cos(pose[2]), jnp.sin(pose[2])])
    robot = jnp.stack([ahead, pose[:2], pose[:2]])  # [3, 2]: after forward, left, right
    future = humans_xy[:, None] + k[None, :, None] * humans_v[:, None]  # [N, K, 2]
    d = jnp.linalg.norm(future[None] - robot[:, None, None], axis=-1)  # [3, N, K]
    counts = valid[:, None] & (k[None] <= steps)
    return jnp.min(jnp.where(counts[None], d, jnp.inf), axis=(1, 2))


def static_clear(obstacles, cell, radius_cells, max_r: int):
    """True when no obstacle cell of bool[H, W] lies within ``radius_cells`` (traced, <= max_r) of
    the continuous cell (col, row) ``cell``; False outside the grid."""
    H, W = obstacles.shape
    c = jnp.round(cell).astype(jnp.int32)
    inside = (c[0] >= 0) & (c[0] < W) & (c[1] >= 0) & (c[1] < H)
    p = jnp.pad(obstacles, max_r, constant_values=True)
    patch = jax.lax.dynamic_slice(p, (jnp.clip(c[1], 0, H - 1), jnp.clip(c[0], 0, W - 1)),
                                  (2 * max_r + 1, 2 * max_r + 1))
    yy, xx = jnp.mgrid[-max_r:max_r + 1, -max_r:max_r + 1]
    disk = yy * yy + xx * xx <= radius_cells * radius_cells
    return inside & ~jnp.any(patch & disk)


def safe_action(action, clear, forward_ok, safe_m, enabled, turn=LEFT):
    """The action to take: ``action`` unless ``enabled`` and its clearance (``clear`` [3] as from
    ``clearances``) is below ``safe_m``, then the candidate with the most clearance (forward only
    when ``forward_ok``) if it has more than the planner's; where the two turns tie for it (both
    stay in place) the turn ``turn`` (LEFT or RIGHT, traced). Stop is kept. Returns (action
    int32, taken bool: the layer overrode the planner)."""
    cand = jnp.array([FORWARD, LEFT, RIGHT], jnp.int32)
    c = jnp.where(jnp.array([True, False, False]) & ~forward_ok, -jnp.inf, clear)  # candidates
    # the planner's own action is judged by the humans alone (a wall ahead is the planner's business)
    mine = jnp.where(action == FORWARD, clear[0], jnp.where(action == LEFT, clear[1], clear[2]))
    best = jnp.argmax(c)
    take = enabled & (action != STOP) & (mine < safe_m) & (c[best] > mine)
    chosen = jnp.where((best > 0) & (clear[1] == clear[2]), turn, cand[best])
    return jnp.where(take, chosen, action).astype(jnp.int32), take
