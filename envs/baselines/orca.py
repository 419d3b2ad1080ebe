"""ORCA (van den Berg, Guy, Lin, Manocha 2011, "Reciprocal n-body collision avoidance"), batched.

The robot's new velocity is the one closest to its preferred velocity (along the true map's
shortest path, as A*) inside the speed circle and every human's ORCA half-plane, found by the
incremental 2-D linear program of RVO2 (``linear_program2``), with RVO2's fallback that minimises
the largest violation when the half-planes leave nothing (``linear_program3``). Fixed-size arrays
of ``max_humans`` lines with masks, so it jits and vmaps; the loops are ``fori_loop``s whose early
exits became flags.

Units: metres and simulator steps (velocities in m per step; the time horizon in steps). Humans
as the observation tier gives them (``obs["humans_xy"]``, ``obs["humans_valid"]``; the default
``oracle`` tier: the simulator's positions), each one's velocity from its last two observations
(a person not observed at the step before is taken as standing). The velocity becomes a
discrete action: turn toward it, forward when aligned, turn in place (the only way to wait
without ending the episode) when it is near zero.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from envs.policy import Policy
from envs.baselines.astar import observed_humans, path_field, path_target
from envs.geometry import wrap_angle
from sncore.actions import FORWARD, LEFT, RIGHT, STOP

__all__ = ["ORCAConfig", "linear_program2", "linear_program3", "make", "orca", "orca_lines", "solve"]

EPS = 1e-5


@dataclasses.dataclass(frozen=True)
class ORCAConfig:
    time_horizon_steps: float = 10.0  # tau: avoid collisions this many steps ahead
    neighbor_dist_m: float = 3.0  # humans farther than this get no half-plane
    radius_margin_m: float = 0.05  # added to robot radius + human radius
    min_speed_frac: float = 0.2  # below this fraction of the step: wait (turn in place)

    def __post_init__(self):
        for name, v, lo, hi in [("orca.time_horizon_steps", self.time_horizon_steps, 1.0, 1000.0),
                                ("orca.neighbor_dist_m", self.neighbor_dist_m, 0.0, 100.0),
                                ("orca.radius_margin_m", self.radius_margin_m, 0.0, 1.0),
                                ("orca.min_speed_frac", self.min_speed_frac, 0.0, 1.0)]:
            if not (lo <= v <= hi) or math.isnan(v):
                raise ValueError(f"{name} must be in [{lo}, {hi}]; got {v!r}")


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


def orca(res: float, robot_radius: float, human_radius: float, max_speed: float, turn_deg: float,
         success_m: float = 0.2, responsibility: float = 1.0, cfg: ORCAConfig = ORCAConfig()):
    """The ORCA baseline as a simulator policy. ``max_speed``: the forward step (m per step);
    ``responsibility``: the share of each avoidance the robot takes (1: humans do not react)."""
    tol = math.radians(turn_deg)

    def init(params, obs, sim):
        return {"field": path_field(sim, res, robot_radius), "prev_pose": obs["pose"],
                "prev_h": obs["humans_xy"], "prev_seen": obs["humans_valid"]}

    def act(params, st, obs, sim):
        pose, goal = obs["pose"], obs["goal"]
        hxy, seen, hvel = observed_humans(obs, st["prev_h"], st["prev_seen"])
        valid = seen & (jnp.linalg.norm(hxy - pose[None, :2], axis=-1) <= cfg.neighbor_dist_m)
        vel = pose[:2] - st["prev_pose"][:2]
        stg, no_path = path_target(st["field"], pose, goal, res)
        to = stg - pose[:2]
        dist_goal = jnp.linalg.norm(goal - pose[:2])
        pref_speed = jnp.minimum(max_speed, dist_goal)
        pref = to / jnp.maximum(jnp.linalg.norm(to), 1e-9) * pref_speed
        comb = jnp.full(hxy.shape[0], robot_radius + human_radius + cfg.radius_margin_m)
        point, direction = orca_lines(pose[:2], vel, hxy, hvel, comb, cfg.time_horizon_steps, responsibility)
        v = solve(point, direction, valid, max_speed, pref)
        speed = jnp.linalg.norm(v)
        moving = speed >= cfg.min_speed_frac * max_speed
        aim = jnp.where(moving, jnp.arctan2(v[1], v[0]), jnp.arctan2(to[1], to[0]))
        err = wrap_angle(aim - pose[2])
        turn = jnp.where(err > 0, LEFT, RIGHT)
        a = jnp.where(moving & (jnp.abs(err) < tol) & ~obs["blocked"], FORWARD, turn)
        a = jnp.where((dist_goal <= success_m * 0.9) | no_path, STOP, a)
        return {"field": st["field"], "prev_pose": pose, "prev_h": hxy, "prev_seen": seen}, a.astype(jnp.int32)

    return Policy(init, act, reads_depth=False)


def make(env) -> Policy:
    c = env.cfg
    return orca(env.res, c.robot.radius_m, c.humans.radius_m, c.robot.forward_m, c.robot.turn_deg, c.success_m,
                responsibility=0.5 if c.humans.react_to_robot else 1.0)
