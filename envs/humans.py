"""Human motion: descend per-waypoint route fields, turn the body, stand at waypoints, keep apart.

Positions are in metres on the fine grid's frame; route fields live on a coarse grid of
``f`` fine cells (coarse cell (r, c) at (c f res, r f res)).
"""

from __future__ import annotations

import math

import flax.struct
import jax
import jax.numpy as jnp

from envs.geometry import cell_of, disk_clear, dot2, mul_exact_terms, norm2, wrap_angle

__all__ = ["HumanState", "init_humans", "step_humans", "replay_humans"]

_SUB = 3  # sub-steps per step: each moves at most about one coarse cell


@flax.struct.dataclass
class HumanState:
    xy: jax.Array  # [N, 2] m
    heading: jax.Array  # [N] rad, the body's yaw
    target: jax.Array  # int32[N] index of the waypoint walked to
    stand: jax.Array  # int32[N] steps left standing
    waited: jax.Array  # int32[N] consecutive steps blocked by others
    finished: jax.Array  # bool[N] route done: stands still for the rest of the episode
    present: jax.Array  # bool[N] in the scene now (replayed crowds: entered and not yet left)


def init_humans(key, ep, cfg_env) -> HumanState:
    hc = cfg_env.humans
    N = ep.human_valid.shape[0]
    xy = ep.human_wp[:, 0]
    d = ep.human_wp[:, 1] - xy
    stand = jax.random.randint(key, (N,), hc.stand_min_steps, hc.stand_max_steps + 1)
    return HumanState(xy=xy, heading=jnp.arctan2(d[:, 1], d[:, 0]), target=jnp.ones(N, jnp.int32),
                      stand=stand, waited=jnp.zeros(N, jnp.int32), finished=jnp.zeros(N, bool),
                      present=ep.human_valid)


def _neighbours(field, r, c):
    h, w = field.shape
    dr, dc = jnp.meshgrid(jnp.arange(-1, 2), jnp.arange(-1, 2), indexing="ij")
    rr, cc = jnp.clip(r + dr, 0, h - 1).ravel(), jnp.clip(c + dc, 0, w - 1).ravel()
    k = jnp.argmin(field[rr, cc])
    return rr[k], cc[k]


def _descend(field, xy, step, cell_m):
    """Move xy toward the lowest of the 3x3 coarse cells around it, by at most ``step`` m."""
    r, c = cell_of(xy, cell_m, field.shape)
    rk, ck = _neighbours(field, r, c)
    target = jnp.array([ck, rk], jnp.float32) * cell_m
    d = target - xy
    dist = norm2(d)
    new = jnp.where(dist <= step, target, xy + mul_exact_terms(d / jnp.maximum(dist, 1e-9), step))
    return new, target, field[r, c]


def _path_heading(field, xy, heading, cell_m, n: int = 5):
    """Heading toward the point n coarse cells down the route (the path's direction, smoothed
    over the grid's 45-degree steps); the current heading where that point is here."""
    r, c = cell_of(xy, cell_m, field.shape)
    for _ in range(n):
        r, c = _neighbours(field, r, c)
    d = jnp.array([c, r], jnp.float32) * cell_m - xy
    return jnp.where(norm2(d) > 1e-3, jnp.arctan2(d[1], d[0]), heading)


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
            xy = jnp.where(ok, cand, jnp.where(norm2(target - xy) <= 1.5 * sub, target, xy))
        return xy, _path_heading(field, hs.xy[i], hs.heading[i], cell_m)

    prop, want = jax.vmap(move_one)(jnp.arange(N))
    moving = (hs.stand <= 0) & valid & ~hs.finished
    if hc.turn_deg > 0:
        # body yaw: turn in place toward the path while it is more than turn_tol off, then walk
        err = wrap_angle(want - hs.heading)
        aligned = jnp.abs(err) <= hc.turn_tol_rad
        turn = jnp.deg2rad(hc.turn_deg)
        walk = moving & aligned
    else:
        walk = moving
    motion = prop - hs.xy
    # Keep apart, one human after the other against the others' positions as already decided
    # this step (so two bodies never come within 2 r + 5 cm): no move into that distance of
    # anyone, nor toward someone close ahead.
    if hc.react_to_robot:
        rrel = robot_xy[None, :] - hs.xy
        near_robot = (dot2(motion, rrel) > 0) & (norm2(rrel) < 1.0)
    else:
        near_robot = jnp.zeros(N, bool)
    idx = jnp.arange(N)

    def settle(i, carry):
        xy, blocked = carry
        others = valid & (idx != i)
        d_new = norm2(prop[i][None] - xy)
        rel = xy - hs.xy[i][None]
        ahead = (dot2(rel, motion[i][None]) > 0) & (norm2(rel) < 0.8)
        b = jnp.any(others & ((d_new < 2 * hc.radius_m + 0.05) | ahead)) | near_robot[i]
        xy = xy.at[i].set(jnp.where(walk[i] & ~b, prop[i], xy[i]))
        return xy, blocked.at[i].set(b)

    if hc.avoidance == "repel":
        # a human waiting for the robot (``react_to_robot``) stands this step, as under blocking
        xy, _ = repel_step(hs, ep, prop, walk & ~near_robot, valid, hc, res)
        blocked = walk & near_robot
    else:
        xy, blocked = jax.lax.fori_loop(0, N, settle, (hs.xy, jnp.zeros(N, bool)))
    if hc.turn_deg > 0:
        heading = jnp.where(moving, wrap_angle(hs.heading + jnp.clip(err, -turn, turn)), hs.heading)
    else:
        mv = xy - hs.xy
        heading = jnp.where(norm2(mv) > 1e-6, jnp.arctan2(mv[:, 1], mv[:, 0]), hs.heading)
    # arrival: within 0.15 m of the target waypoint -> stand, then walk to the next one
    tgt_xy = ep.human_wp[idx, hs.target]
    arrived = norm2(xy - tgt_xy) < 0.15
    waited = jnp.where(walk & blocked, hs.waited + 1, 0)
    reroute = waited > 10  # a stand-off: give up this waypoint
    nxt = (arrived | reroute) & moving
    last = hs.target == K - 1
    if hc.route == "loop":
        target = jnp.where(nxt, (hs.target + 1) % K, hs.target)
        finished = hs.finished
    else:  # after the last waypoint: stand for the rest of the episode
        target = jnp.where(nxt & ~last, hs.target + 1, hs.target)
        finished = hs.finished | (nxt & last)
    stand_new = jax.random.randint(key, (N,), hc.stand_min_steps, hc.stand_max_steps + 1)
    stand = jnp.where(arrived & moving, stand_new, jnp.maximum(hs.stand - 1, 0))
    return HumanState(xy=xy, heading=heading, target=target, stand=stand,
                      waited=jnp.where(reroute, 0, waited), finished=finished, present=hs.present)


REPEL_RANGE_M = 2.0  # the released benchmark's human-human avoidance: neighbours within 2 m
REPEL_COS = 0.5  # in front: cos(angle between the heading and the neighbour) > 0.5
REPEL_GAIN = 8.0  # push 8 v exp(-d^2 / REPEL_SCALE_M2) away from each
REPEL_SCALE_M2 = 8.0
# Taylor coefficients 1/k!, k = 0..9: on [-0.5, 0] the truncation error is below 3e-10.
_EXP_COEF = tuple(1.0 / math.factorial(k) for k in range(10))


def exp_small(x):
    """exp(x) for x in [-0.5, 0] (clipped to it), from multiplies and adds only.

    XLA:CPU's exp gives different float32 bits for the same input depending on how a loop is
    vectorised (arrays of 3, 5, 7 elements against 1, 2, 4, 8 or more), so under it a result would
    change with the episodes per device. Horner's rule uses only fused multiply-adds, which XLA
    emits the same way for every shape. Within 2 ulp of exp on the interval."""
    x = jnp.clip(x, -0.5, 0.0)
    acc = jnp.full_like(x, _EXP_COEF[-1])
    for c in _EXP_COEF[-2::-1]:
        acc = acc * x + c
    return acc


def push_decay(d):
    """exp(-d^2 / 8) of the released push for distances d [m] below 2 m (any shape)."""
    return exp_small(-d * d / REPEL_SCALE_M2)


def repel_step(hs, ep, prop, walk, valid, hc, res):
    """The released benchmark's avoidance: a walking human steps, at its own speed v, along its
    path direction v u plus the sum over the humans within 2 m in front of it of a push
    8 v exp(-d^2 / 8) away from them (positions of the step's start); a step that would put the
    body in a wall takes the path's step instead. Bodies may overlap: nothing else keeps them
    apart. Returns (xy [N, 2], blocked bool[N]: never, no stand-offs)."""
    N = hs.xy.shape[0]
    motion = prop - hs.xy
    v = norm2(motion)
    u = motion / jnp.maximum(v, 1e-9)[:, None]
    rel = hs.xy[None, :, :] - hs.xy[:, None, :]  # [i, j]: x_j - x_i
    d = norm2(rel)
    unit = rel / jnp.maximum(d, 1e-9)[..., None]
    facing = jnp.stack([jnp.cos(hs.heading), jnp.sin(hs.heading)], -1)
    ahead = dot2(unit, facing[:, None, :]) > REPEL_COS
    near = valid[None, :] & ~jnp.eye(N, dtype=bool) & (d < REPEL_RANGE_M) & ahead & (d > 1e-9)
    w = jnp.where(near, REPEL_GAIN * v[:, None] * push_decay(d), 0.0)
    push = mul_exact_terms(w[:, 0, None], unit[:, 0])
    for j in range(1, N):  # a fixed order of the sum over neighbours (a reduction's is not)
        push = push + mul_exact_terms(w[:, j, None], unit[:, j])
    want = mul_exact_terms(v[:, None], u) - push
    n = norm2(want)
    step = jnp.where((n > 1e-9)[:, None], want / jnp.maximum(n, 1e-9)[:, None] * v[:, None], 0.0)
    cand = hs.xy + step
    ok = disk_clear(ep.clear_m, res, cand, hc.radius_m)
    new = jnp.where(ok[:, None], cand, prop)
    return jnp.where(walk[:, None], new, hs.xy), jnp.zeros(N, bool)


def replay_humans(ep, t, prev: HumanState | None = None) -> HumanState:
    """Replayed pedestrians at simulator step t: positions and presence from the episode's table
    (``ep.replay_xy`` [T + 1, N, 2], ``ep.replay_on`` [T + 1, N]), headings from their motion
    (kept while standing). They do not react to anyone."""
    T1 = ep.replay_xy.shape[0]
    t = jnp.clip(t, 0, T1 - 1)
    xy = ep.replay_xy[t]
    nxt = ep.replay_xy[jnp.minimum(t + 1, T1 - 1)]
    d = jnp.where((t + 1 < T1), nxt - xy, xy - ep.replay_xy[jnp.maximum(t - 1, 0)])
    moving = norm2(d) > 1e-4
    old = jnp.zeros(xy.shape[0]) if prev is None else prev.heading
    heading = jnp.where(moving, jnp.arctan2(d[:, 1], d[:, 0]), old)
    N = xy.shape[0]
    return HumanState(xy=xy, heading=heading, target=jnp.zeros(N, jnp.int32), stand=jnp.zeros(N, jnp.int32),
                      waited=jnp.zeros(N, jnp.int32), finished=jnp.zeros(N, bool),
                      present=ep.replay_on[t] & ep.human_valid)
