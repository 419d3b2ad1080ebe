"""Human motion: descend per-waypoint route fields, turn the body, stand at waypoints, keep apart.

Positions are in metres on the fine grid's frame; route fields live on a coarse grid of
``f`` fine cells (coarse cell (r, c) at (c f res, r f res)).
"""

from __future__ import annotations

import math

import flax.struct
import jax
import jax.numpy as jnp

from envs.rvo import orca_lines, solve
from envs.geometry import axis_offset, cell_of, disk_clear, dot2, mul_exact_terms, norm2, wrap_angle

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
    vel: jax.Array = None  # [N, 2] m/s, the social force model's velocity (zeros for the others)


def init_humans(key, ep, cfg_env) -> HumanState:
    hc = cfg_env.humans
    N = ep.human_valid.shape[0]
    xy = ep.human_wp[:, 0]
    d = ep.human_wp[:, 1] - xy
    stand = jax.random.randint(key, (N,), hc.stand_min_steps, hc.stand_max_steps + 1)
    return HumanState(xy=xy, heading=jnp.arctan2(d[:, 1], d[:, 0]), target=jnp.ones(N, jnp.int32),
                      stand=stand, waited=jnp.zeros(N, jnp.int32), finished=jnp.zeros(N, bool),
                      present=ep.human_valid, vel=jnp.zeros((N, 2), jnp.float32))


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


def step_humans(key, hs: HumanState, ep, robot_xy, cfg_env, res: float, f: int, robot_prev_xy=None,
                robot_seen: bool = True, robot_heading=0.0) -> HumanState:
    """One step of every human. ``robot_xy`` [2]: the robot after its move (m); ``robot_prev_xy``
    [2] before it (the social force model reads the robot's velocity from the two);
    ``robot_heading`` (rad) after it: the models that see the robot keep out of its footprint
    (with ``robot.body_length_m``, the capsule along the heading).
    ``robot_seen`` False: the humans of the same episode without the robot (for the disturbance
    metric: nothing they do depends on it)."""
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
    if hc.turn_deg > 0 and hc.avoidance not in ("social_force", "orca"):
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
    if hc.react_to_robot and robot_seen:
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

    vel = hs.vel
    if hc.avoidance == "repel":
        # a human waiting for the robot (``react_to_robot``) stands this step, as under blocking
        xy, _ = repel_step(hs, ep, prop, walk & ~near_robot, valid, hc, res)
        blocked = walk & near_robot
    elif hc.avoidance in ("social_force", "orca"):
        rp = robot_xy if robot_prev_xy is None else robot_prev_xy
        step = social_force_step if hc.avoidance == "social_force" else orca_crowd_step
        rc = cfg_env.robot
        half = max(0.0, 0.5 * rc.body_length_m - rc.radius_m) if rc.body_length_m > 0 else 0.0
        xy, vel, blocked = step(hs, ep, prop, walk, valid, robot_xy, rp, hc, res, rc.radius_m, robot_seen,
                                robot_half=half, robot_heading=robot_heading)
    else:
        xy, blocked = jax.lax.fori_loop(0, N, settle, (hs.xy, jnp.zeros(N, bool)))
    if hc.avoidance in ("social_force", "orca"):  # the body faces its velocity (no turning in place)
        heading = jnp.where(norm2(vel) > 1e-3, jnp.arctan2(vel[:, 1], vel[:, 0]), hs.heading)
    elif hc.turn_deg > 0:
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
                      waited=jnp.where(reroute, 0, waited), finished=finished, present=hs.present, vel=vel)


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


# The social force model of Helbing & Molnar (1995), Phys. Rev. E 51, 4282, with its published
# values: relaxation time tau 0.5 s; pedestrian repulsion V0 = 2.1 m^2/s^2 with range sigma = 0.3 m
# on the elliptical distance b of a neighbour stepping v dt_b ahead (dt_b = 2 s); wall repulsion
# U0 = 10 m^2/s^2 with range R = 0.2 m; neighbours outside the 200-degree view weigh c = 0.5; the
# speed capped at 1.3 times the desired speed. Time: a human's step (human_speed m) is taken at
# the model's mean desired speed, 1.34 m/s, so one simulator step lasts step_m / 1.34 s.
SF_TAU_S = 0.5
SF_V0 = 2.1
SF_SIGMA_M = 0.3
SF_DT_B_S = 2.0
SF_U0 = 10.0
SF_R_M = 0.2
SF_COS_PHI = math.cos(math.radians(100.0))
SF_C = 0.5
SF_VMAX = 1.3
SF_SPEED_MS = 1.34


def exp_neg(x):
    """exp(-x) for x >= 0 (float32; x clipped to 80), from multiplies, adds and an exact power of
    two: the same bits in every compiled program (``exp_small``'s reason). exp(-x) = 2^-k exp(-r),
    k = round(x / ln 2), r = x - k ln 2 with ln 2 split in two (Cody and Waite: k ln2_hi is exact),
    |r| <= ln 2 / 2; within 2 ulp."""
    x = jnp.clip(jnp.asarray(x, jnp.float32), 0.0, 80.0)
    k = jnp.round(x * (1.0 / math.log(2.0)))
    r = (x - k * _LN2_HI) - k * _LN2_LO
    acc = jnp.full_like(r, 1.0 / math.factorial(10))
    for n in range(9, -1, -1):
        acc = acc * -r + 1.0 / math.factorial(n)
    return acc * jax.lax.bitcast_convert_type((127 - k.astype(jnp.int32)) << 23, jnp.float32)


_LN2_HI = 0.693145751953125  # 16 significant bits: k ln2_hi is exact for k < 2^8
_LN2_LO = 1.4286068203094172e-06  # ln 2 - _LN2_HI


def sf_pair_force(r, vb_dt, eb):
    """Helbing-Molnar repulsion on a from b: -grad_r V0 exp(-b(r) / sigma), r = x_a - x_b [..., 2]
    (m), b stepping s = vb_dt (m) along its unit direction eb [..., 2]; 2 b = sqrt((|r| + |r - s
    eb|)^2 - s^2). Returns the force per unit mass [..., 2] (m/s^2), pointing away from b."""
    s = vb_dt[..., None]
    q = r - mul_exact_terms(s, eb)
    a_len = jnp.maximum(norm2(r), 1e-6)
    q_len = jnp.maximum(norm2(q), 1e-6)
    S = a_len + q_len
    b = 0.5 * jnp.sqrt(jnp.maximum(mul_exact_terms(S, S) - mul_exact_terms(vb_dt, vb_dt), 1e-12))
    db = (r / a_len[..., None] + q / q_len[..., None]) * (S / (4.0 * jnp.maximum(b, 1e-6)))[..., None]
    return db * (SF_V0 / SF_SIGMA_M * exp_neg(b / SF_SIGMA_M))[..., None]


def wall_normal(clear_m, res: float, xy):
    """(distance to the nearest wall (m), unit normal pointing away from it [..., 2]) at xy [..., 2]
    from the clearance field: the distance to the nearest occupied cell's centre less half a cell,
    the normal from the field's central differences (zero where the field is flat)."""
    H, W = clear_m.shape
    r, c = cell_of(xy, res, clear_m.shape)
    d = clear_m[r, c] - 0.5 * res
    gx = clear_m[r, jnp.minimum(c + 1, W - 1)] - clear_m[r, jnp.maximum(c - 1, 0)]
    gy = clear_m[jnp.minimum(r + 1, H - 1), c] - clear_m[jnp.maximum(r - 1, 0), c]
    g = jnp.stack([gx, gy], -1)
    n = norm2(g)
    return d, jnp.where((n > 1e-9)[..., None], g / jnp.maximum(n, 1e-9)[..., None], 0.0)


def social_force_accel(xy, vel, desired, walk, valid, robot_xy, robot_vel, clear_m, res, dt, robot_seen=True,
                       robot_half: float = 0.0, robot_heading=0.0):
    """Every human's acceleration (m/s^2) [N, 2]: the drive toward its desired velocity ``desired``
    [N, 2] (m/s; zero while standing), the repulsion of the other present humans and of the
    robot (an agent they see, stepping robot_vel dt_b ahead; with ``robot_half`` > 0 a capsule,
    which repels from the nearest point of its axis) weighed by the field of view, and the
    nearest wall's repulsion U0 / R exp(-d / R) along its normal."""
    N = xy.shape[0]
    drive = (desired - vel) / SF_TAU_S
    speed = norm2(vel)
    heading = jnp.where((speed > 1e-6)[:, None], vel / jnp.maximum(speed, 1e-6)[:, None], desired / jnp.maximum(
        norm2(desired), 1e-6)[:, None])

    def from_agent(xb, vb, r=None):  # on every human from an agent at xb [2] with velocity vb [2]
        vb_len = norm2(vb)
        eb = jnp.where(vb_len > 1e-6, vb / jnp.maximum(vb_len, 1e-6), 0.0)
        r = xy - xb[None] if r is None else r  # r [N, 2]: from the agent's nearest point to each human
        f = sf_pair_force(r, jnp.broadcast_to(vb_len * SF_DT_B_S, (N,)), jnp.broadcast_to(eb, (N, 2)))
        dist = jnp.maximum(norm2(r), 1e-6)
        seen = dot2(heading, -r) >= dist * SF_COS_PHI  # b within a's 200-degree view
        return f * jnp.where(seen, 1.0, SF_C)[:, None]

    total = drive
    for j in range(N):  # a fixed order of the sum over neighbours
        f = from_agent(xy[j], vel[j])
        on = valid[j] & (jnp.arange(N) != j)
        total = total + jnp.where(on[:, None], f, 0.0)
    if robot_seen:
        r_axis = axis_offset(xy, robot_xy, robot_heading, robot_half) if robot_half > 0 else None
        total = total + from_agent(robot_xy, robot_vel, r_axis)
    d, n = wall_normal(clear_m, res, xy)
    total = total + n * (SF_U0 / SF_R_M * exp_neg(jnp.maximum(d, 0.0) / SF_R_M))[:, None]
    return jnp.where(valid[:, None], total, 0.0)


def social_force_step(hs, ep, prop, walk, valid, robot_xy, robot_prev_xy, hc, res, robot_r: float,
                      robot_seen: bool = True, robot_half: float = 0.0, robot_heading=0.0):
    """The social force model's step: desired velocity along the route (toward ``prop``, the
    route's step, at the human's own speed; zero while standing), the acceleration integrated over
    one step (semi-implicit Euler, the speed capped at 1.3 times the desired one), then the hard
    limits of ``_settle`` (the invariants the forces alone do not keep). Returns (xy [N, 2], vel
    [N, 2] m/s, blocked bool[N])."""
    dt = hc.step_m / SF_SPEED_MS  # s per simulator step
    motion = prop - hs.xy
    v_des = ep.human_speed / dt  # m/s
    m_len = norm2(motion)
    desired = jnp.where((walk & (m_len > 1e-9))[:, None], motion / jnp.maximum(m_len, 1e-9)[:, None] * v_des[:, None], 0.0)
    robot_vel = (robot_xy - robot_prev_xy) / dt
    acc = social_force_accel(hs.xy, hs.vel, desired, walk, valid, robot_xy, robot_vel, ep.clear_m, res, dt, robot_seen,
                             robot_half, robot_heading)
    vel = hs.vel + acc * dt
    sp = norm2(vel)
    cap = SF_VMAX * v_des
    vel = jnp.where((sp > cap)[:, None], vel * (cap / jnp.maximum(sp, 1e-9))[:, None], vel)
    return _settle(hs, ep, vel, dt, valid, walk, robot_xy, hc, res, robot_r, robot_seen, robot_half, robot_heading)


# ORCA crowds as iGibson's social navigation task builds them with RVO2 (shared notes, peers):
# neighbour distance 5 m, time horizon 2 s, every agent (the robot too) taking half of each
# avoidance (RVO2's reciprocity), radii as the bodies' plus 5 cm, each human's speed at most its own.
ORCA_NEIGHBOR_M = 5.0
ORCA_HORIZON_S = 2.0
ORCA_MARGIN_M = 0.05


def orca_crowd_velocity(xy, vel_step, pref, speed, valid, robot_xy, robot_step, hc, robot_r, tau_steps,
                        robot_seen=True):
    """Every human's ORCA velocity (m per step) [N, 2]: the one closest to its preferred step
    ``pref`` [N, 2] within its speed ``speed`` [N] and the half-planes of the other present humans
    and of the robot (an agent stepping ``robot_step`` [2]) within ``ORCA_NEIGHBOR_M``, each
    agent responsible for half (RVO2's ``computeNewVelocity``, ``envs.rvo``)."""
    N = xy.shape[0]
    pos = jnp.concatenate([xy, robot_xy[None]])
    vels = jnp.concatenate([vel_step, robot_step[None]])
    comb = jnp.concatenate([jnp.full(N, 2 * hc.radius_m + ORCA_MARGIN_M), jnp.full(1, hc.radius_m + robot_r + ORCA_MARGIN_M)])
    on = jnp.concatenate([valid, jnp.array([robot_seen])])

    def one(i):
        point, direction = orca_lines(xy[i], vel_step[i], pos, vels, comb, tau_steps, 0.5)
        near = on & (jnp.arange(N + 1) != i) & (norm2(pos - xy[i][None]) <= ORCA_NEIGHBOR_M)
        return solve(point, direction, near, speed[i], pref[i])

    return jnp.where(valid[:, None], jax.vmap(one)(jnp.arange(N)), 0.0)


def orca_crowd_step(hs, ep, prop, walk, valid, robot_xy, robot_prev_xy, hc, res, robot_r: float,
                    robot_seen: bool = True, robot_half: float = 0.0, robot_heading=0.0):
    """ORCA crowds: each walking human prefers its route's step (toward ``prop``, at its own
    speed; standing: zero), takes its ORCA velocity, then the hard limits of ``_settle``.
    Returns (xy [N, 2], vel [N, 2] m/s, blocked bool[N])."""
    dt = hc.step_m / SF_SPEED_MS  # s per simulator step (as the social force model)
    pref = jnp.where(walk[:, None], prop - hs.xy, 0.0)
    v = orca_crowd_velocity(hs.xy, hs.vel * dt, pref, ep.human_speed, valid, robot_xy, robot_xy - robot_prev_xy,
                            hc, robot_r + robot_half, ORCA_HORIZON_S / dt, robot_seen)  # (a capsule: its enclosing disk)
    return _settle(hs, ep, v / dt, dt, valid, walk, robot_xy, hc, res, robot_r, robot_seen, robot_half, robot_heading)


def _settle(hs, ep, vel, dt, valid, walk, robot_xy, hc, res, robot_r, robot_seen, robot_half: float = 0.0,
            robot_heading=0.0):
    """The hard limits of the force-based models: each human in turn (against the others'
    positions as already decided this step) takes its step ``vel dt`` unless it would put the body
    in a wall, within 2 r + 5 cm of another body or within r + the robot's radius of the robot's
    axis (its centre, or with ``robot_half`` > 0 the segment of that half length along
    ``robot_heading``: the footprint the collision test uses); then
    the part of the step along what blocks it, else none. Returns (xy [N, 2], vel [N, 2] m/s,
    blocked bool[N]: walking humans that could not move)."""
    N = hs.xy.shape[0]
    idx = jnp.arange(N)
    _, wall_n = wall_normal(ep.clear_m, res, hs.xy)
    gap = 2 * hc.radius_m + 0.05

    def clash(i, p, xy):  # (blocked, unit normal away from what blocks) for human i at p
        others = valid & (idx != i)
        d = jnp.where(others, norm2(p[None] - xy), jnp.inf)
        j = jnp.argmin(d)
        body = d[j] < gap
        if robot_half > 0:
            d_robot = norm2(axis_offset(p, robot_xy, robot_heading, robot_half))
        else:
            d_robot = norm2(p - robot_xy)
        near_robot = (d_robot < hc.radius_m + robot_r) & robot_seen
        wall = ~disk_clear(ep.clear_m, res, p[None], hc.radius_m)[0]
        away_j = hs.xy[i] - xy[j]
        away_r = axis_offset(hs.xy[i], robot_xy, robot_heading, robot_half) if robot_half > 0 else hs.xy[i] - robot_xy
        away = jnp.where(near_robot & ~(body & (d[j] < d_robot)), away_r, jnp.where(body, away_j, wall_n[i]))
        n = away / jnp.maximum(norm2(away), 1e-9)
        return body | near_robot | wall, n

    def settle(i, carry):
        # The step the forces give, else its part that slides along what blocks it (the
        # approach toward that body, or into the wall, removed), else none: as the robot slides
        # along walls. A hard limit the forces alone do not keep: no body in a wall or another.
        xy, v_out, stop = carry
        v = vel[i]
        b1, n = clash(i, hs.xy[i] + v * dt, xy)
        v_slide = v - jnp.minimum(dot2(v, n), 0.0) * n
        b2, _ = clash(i, hs.xy[i] + v_slide * dt, xy)
        v_new = jnp.where(~b1, v, jnp.where(~b2, v_slide, 0.0))
        moved = valid[i] & ~(b1 & b2)
        xy = xy.at[i].set(jnp.where(moved, hs.xy[i] + v_new * dt, xy[i]))
        return xy, v_out.at[i].set(jnp.where(moved, v_new, 0.0)), stop.at[i].set((b1 & b2) | ~valid[i])

    xy, vel, stop = jax.lax.fori_loop(0, N, settle, (hs.xy, jnp.zeros_like(vel), jnp.zeros(N, bool)))
    return xy, vel, stop & walk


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
                      present=ep.replay_on[t] & ep.human_valid, vel=jnp.zeros((N, 2), jnp.float32))
