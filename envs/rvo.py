"""RVO2's velocity solver (van den Berg, Guy, Lin, Manocha 2011, "Reciprocal n-body collision
avoidance"), batched: the ORCA half-planes of an agent's neighbours (``orca_lines``) and the
velocity closest to a preferred one inside the speed circle and every half-plane, found by RVO2's
incremental 2-D linear program (``linear_program2``), with its fallback that minimises the largest
violation when the half-planes leave nothing (``linear_program3``). Fixed-size arrays of lines
with masks, so it jits and vmaps; the loops are ``fori_loop``s whose early exits became flags.

Used by the simulator's ORCA crowds (``envs.humans``) and by the ORCA baseline
(``envs.baselines.orca``). Units are the caller's: positions in m, velocities in m per step, the
time horizon in steps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["linear_program2", "linear_program3", "orca_lines", "solve"]

EPS = 1e-5


def _det(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _perp(d):
    return jnp.stack([d[..., 1], -d[..., 0]], -1)


def orca_lines(pos, vel, other_pos, other_vel, combined_r, tau, responsibility, dt: float = 1.0):
    """ORCA half-planes of one agent against N others (RVO2 ``computeNewVelocity``).

    pos, vel [2]; other_pos, other_vel [N, 2]; combined_r [N] (m). A velocity v is allowed by line
    i when det(direction_i, v - point_i) >= 0 (left of the directed line). Returns point [N, 2],
    direction [N, 2] (unit)."""
    rel_p = other_pos - pos[None]
    rel_v = vel[None] - other_vel
    dist_sq = jnp.sum(rel_p ** 2, -1)
    r_sq = combined_r ** 2
    inv_tau = 1.0 / tau
    # no collision yet: the truncated cone's cut-off circle or one of its legs
    w = rel_v - inv_tau * rel_p
    w_len_sq = jnp.sum(w ** 2, -1)
    dot1 = jnp.sum(w * rel_p, -1)
    on_circle = (dot1 < 0) & (dot1 ** 2 > r_sq * w_len_sq)
    w_len = jnp.sqrt(jnp.maximum(w_len_sq, 1e-20))
    unit_w = w / w_len[:, None]
    dir_c = _perp(unit_w)
    u_c = (combined_r * inv_tau - w_len)[:, None] * unit_w
    leg = jnp.sqrt(jnp.maximum(dist_sq - r_sq, 0.0))
    px, py = rel_p[:, 0], rel_p[:, 1]
    left = jnp.stack([px * leg - py * combined_r, px * combined_r + py * leg], -1) / dist_sq[:, None]
    right = -jnp.stack([px * leg + py * combined_r, -px * combined_r + py * leg], -1) / dist_sq[:, None]
    dir_l = jnp.where((_det(rel_p, w) > 0)[:, None], left, right)
    u_l = jnp.sum(rel_v * dir_l, -1)[:, None] * dir_l - rel_v
    dir_free = jnp.where(on_circle[:, None], dir_c, dir_l)
    u_free = jnp.where(on_circle[:, None], u_c, u_l)
    # already overlapping: the cut-off circle of one time step
    w2 = rel_v - rel_p / dt
    w2_len = jnp.sqrt(jnp.maximum(jnp.sum(w2 ** 2, -1), 1e-20))
    unit_w2 = w2 / w2_len[:, None]
    dir_x = _perp(unit_w2)
    u_x = (combined_r / dt - w2_len)[:, None] * unit_w2
    hit = dist_sq <= r_sq
    direction = jnp.where(hit[:, None], dir_x, dir_free)
    u = jnp.where(hit[:, None], u_x, u_free)
    point = vel[None] + responsibility * u
    return point, direction


def _lp1(point, direction, valid, i, radius, opt, direction_opt):
    """Optimise on line i subject to the lines before it and the speed circle (RVO2
    ``linearProgram1``). Returns (ok, result)."""
    p_i, d_i = point[i], direction[i]
    dot = jnp.dot(p_i, d_i)
    disc = dot ** 2 + radius ** 2 - jnp.dot(p_i, p_i)
    ok = disc >= 0
    s = jnp.sqrt(jnp.maximum(disc, 0.0))
    t_left, t_right = -dot - s, -dot + s

    def body(j, c):
        ok, tl, tr = c
        use = (j < i) & valid[j]
        den = _det(d_i, direction[j])
        num = _det(direction[j], p_i - point[j])
        parallel = jnp.abs(den) <= EPS
        ok = ok & ~(use & parallel & (num < 0))
        t = num / jnp.where(parallel, 1.0, den)
        upd = use & ~parallel
        tr = jnp.where(upd & (den >= 0), jnp.minimum(tr, t), tr)
        tl = jnp.where(upd & (den < 0), jnp.maximum(tl, t), tl)
        ok = ok & ~(upd & (tl > tr))
        return ok, tl, tr

    ok, t_left, t_right = jax.lax.fori_loop(0, point.shape[0], body, (ok, t_left, t_right))
    t_opt = jnp.dot(d_i, opt - p_i)
    t_dir = jnp.where(jnp.dot(opt, d_i) > 0, t_right, t_left)
    t = jnp.where(direction_opt, t_dir, jnp.clip(t_opt, t_left, t_right))
    return ok, p_i + t * d_i


def linear_program2(point, direction, valid, radius, opt, direction_opt=False):
    """The velocity closest to ``opt`` (or, with ``direction_opt``, furthest along the unit
    ``opt``) inside the circle of ``radius`` and every valid half-plane (RVO2 ``linearProgram2``).
    Returns (index of the first line that could not be met, or N; result [2])."""
    N = point.shape[0]
    n_opt = jnp.linalg.norm(opt)
    clipped = jnp.where(n_opt > radius, opt / jnp.maximum(n_opt, 1e-12) * radius, opt)
    result = jnp.where(direction_opt, opt * radius, clipped)

    def body(i, c):
        fail, res = c
        violated = valid[i] & (fail == N) & (_det(direction[i], point[i] - res) > 0)
        ok, new = _lp1(point, direction, valid, i, radius, opt, direction_opt)
        res = jnp.where(violated & ok, new, res)
        fail = jnp.where(violated & ~ok, i, fail)
        return fail, res

    return jax.lax.fori_loop(0, N, body, (jnp.int32(N), result))


def linear_program3(point, direction, valid, begin, radius, result):
    """RVO2's fallback (``linearProgram3``, no static obstacle lines): from line ``begin`` on,
    the velocity that minimises the largest violation of the half-planes."""
    N = point.shape[0]

    def outer(i, c):
        res, distance = c
        run = (i >= begin) & valid[i] & (_det(direction[i], point[i] - res) > distance)
        # the lines j < i projected onto line i
        det_ij = _det(direction[i][None], direction)  # [N]
        parallel = jnp.abs(det_ij) <= EPS
        same = parallel & (jnp.sum(direction[i][None] * direction, -1) > 0)
        p_par = 0.5 * (point[i][None] + point)
        p_cross = point[i][None] + (_det(direction, point[i][None] - point) / jnp.where(parallel, 1.0, det_ij))[:, None] * direction[i][None]
        proj_p = jnp.where(parallel[:, None], p_par, p_cross)
        dd = direction - direction[i][None]
        proj_d = dd / jnp.maximum(jnp.linalg.norm(dd, axis=-1, keepdims=True), 1e-12)
        proj_valid = (jnp.arange(N) < i) & valid & ~same
        d_opt = jnp.array([-direction[i][1], direction[i][0]])
        fail, new = linear_program2(proj_p, proj_d, proj_valid, radius, d_opt, True)
        # RVO2 keeps the previous result when this fails, which only happens by round-off
        new = jnp.where(fail < N, res, new)
        res = jnp.where(run, new, res)
        distance = jnp.where(run, _det(direction[i], point[i] - res), distance)
        return res, distance

    res, _ = jax.lax.fori_loop(0, N, outer, (result, jnp.float32(0.0)))
    return res


def solve(point, direction, valid, radius, pref):
    """The ORCA velocity: linear_program2, and linear_program3 where it is infeasible."""
    N = point.shape[0]
    fail, res = linear_program2(point, direction, valid, radius, pref)
    return jnp.where(fail < N, linear_program3(point, direction, valid, fail, radius, res), res)
