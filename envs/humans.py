"""Human motion: descend per-waypoint route fields, stand at waypoints, keep apart.

Positions are in metres on the fine grid's frame; route fields live on a coarse grid of
``f`` fine cells (coarse cell (r, c) at (c f res, r f res)).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from envs.geometry import disk_clear

__all__ = ["HumanState", "init_humans", "step_humans"]

_SUB = 3  # sub-steps per step: each moves at most about one coarse cell


@flax.struct.dataclass
class HumanState:
    xy: jax.Array  # [N, 2] m
    heading: jax.Array  # [N] rad
    target: jax.Array  # int32[N] index of the waypoint walked to
    stand: jax.Array  # int32[N] steps left standing
    waited: jax.Array  # int32[N] consecutive steps blocked by others


def init_humans(key, ep, cfg_env) -> HumanState:
    N = ep.human_valid.shape[0]
    xy = ep.human_wp[:, 0]
    d = ep.human_wp[:, 1] - xy
    stand = jax.random.randint(key, (N,), 0, cfg_env.humans.stand_max_steps + 1)
    return HumanState(xy=xy, heading=jnp.arctan2(d[:, 1], d[:, 0]), target=jnp.ones(N, jnp.int32),
                      stand=stand, waited=jnp.zeros(N, jnp.int32))


def _descend(field, xy, step, cell_m):
    """Move xy toward the lowest of the 3x3 coarse cells around it, by at most ``step`` m."""
    h, w = field.shape
    c = jnp.clip(jnp.round(xy[0] / cell_m).astype(jnp.int32), 0, w - 1)
    r = jnp.clip(jnp.round(xy[1] / cell_m).astype(jnp.int32), 0, h - 1)
    dr, dc = jnp.meshgrid(jnp.arange(-1, 2), jnp.arange(-1, 2), indexing="ij")
    rr, cc = jnp.clip(r + dr, 0, h - 1).ravel(), jnp.clip(c + dc, 0, w - 1).ravel()
    vals = field[rr, cc]
    k = jnp.argmin(vals)
    target = jnp.array([cc[k], rr[k]], jnp.float32) * cell_m
    d = target - xy
    dist = jnp.linalg.norm(d)
    new = jnp.where(dist <= step, target, xy + d / jnp.maximum(dist, 1e-9) * step)
    return new, target, field[r, c]


def step_humans(key, hs: HumanState, ep, robot_xy, cfg_env, res: float, f: int) -> HumanState:
    hc = cfg_env.humans
    N = hs.xy.shape[0]
    cell_m = f * res
    K = ep.human_wp.shape[1]
    valid = ep.human_valid

    def move_one(i):
        field = ep.human_fields[i, hs.target[i]]
        xy = hs.xy[i]
        sub = ep.human_speed[i] / _SUB
        for _ in range(_SUB):
            cand, target, _ = _descend(field, xy, sub, cell_m)
            ok = disk_clear(ep.clear_m, res, cand, hc.radius_m)
            # between two walkable coarse centres the conservative test can fail: snap instead
            xy = jnp.where(ok, cand, jnp.where(jnp.linalg.norm(target - xy) <= 1.5 * sub, target, xy))
        return xy

    prop = jax.vmap(move_one)(jnp.arange(N))
    moving = (hs.stand <= 0) & valid
    # keep apart: no move that brings a human within 2 r + 5 cm of another, or that walks into
    # someone close ahead
    dvec = prop[:, None, :] - hs.xy[None, :, :]
    dist_new = jnp.linalg.norm(dvec, axis=-1)
    others = valid[None, :] & ~jnp.eye(N, dtype=bool)
    motion = prop - hs.xy
    rel = hs.xy[None, :, :] - hs.xy[:, None, :]  # j relative to i
    ahead = (jnp.einsum("id,ijd->ij", motion, rel) > 0) & (jnp.linalg.norm(rel, axis=-1) < 0.8)
    blocked = jnp.any(others & ((dist_new < 2 * hc.radius_m + 0.05) | ahead), axis=1)
    if hc.react_to_robot:
        rrel = robot_xy[None, :] - hs.xy
        blocked = blocked | ((jnp.einsum("id,id->i", motion, rrel) > 0) & (jnp.linalg.norm(rrel, axis=-1) < 1.0))
    go = moving & ~blocked
    xy = jnp.where(go[:, None], prop, hs.xy)
    mv = xy - hs.xy
    heading = jnp.where(jnp.linalg.norm(mv, axis=-1) > 1e-6, jnp.arctan2(mv[:, 1], mv[:, 0]), hs.heading)
    # arrival: within 0.15 m of the target waypoint -> stand, then walk to the next one
    tgt_xy = ep.human_wp[jnp.arange(N), hs.target]
    arrived = jnp.linalg.norm(xy - tgt_xy, axis=-1) < 0.15
    waited = jnp.where(moving & blocked, hs.waited + 1, 0)
    reroute = waited > 10  # a stand-off: give up this waypoint
    nxt = arrived | reroute
    target = jnp.where(nxt, (hs.target + 1) % K, hs.target)
    stand_new = jax.random.randint(key, (N,), 0, hc.stand_max_steps + 1)
    stand = jnp.where(arrived & moving, stand_new, jnp.maximum(hs.stand - 1, 0))
    return HumanState(xy=xy, heading=heading, target=target, stand=stand,
                      waited=jnp.where(reroute, 0, waited))
