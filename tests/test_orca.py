"""ORCA: half-planes, the incremental linear program and its fallback, against a plain NumPy port
of RVO2 (early returns, Python lists), and two agents passing head-on."""

import dataclasses
import math
from types import SimpleNamespace as NS

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import rvo
from envs.baselines import orca

EPS = 1e-5


def det(a, b):
    return a[0] * b[1] - a[1] * b[0]


def np_lines(pos, vel, others, r, tau, resp, dt=1.0):
    lines = []
    for op, ov in others:
        rp, rv = op - pos, vel - ov
        dsq, rsq = rp @ rp, r * r
        if dsq > rsq:
            w = rv - rp / tau
            wl2 = w @ w
            d1 = w @ rp
            if d1 < 0 and d1 * d1 > rsq * wl2:
                wl = math.sqrt(wl2)
                uw = w / wl
                d = np.array([uw[1], -uw[0]])
                u = (r / tau - wl) * uw
            else:
                leg = math.sqrt(dsq - rsq)
                if det(rp, w) > 0:
                    d = np.array([rp[0] * leg - rp[1] * r, rp[0] * r + rp[1] * leg]) / dsq
                else:
                    d = -np.array([rp[0] * leg + rp[1] * r, -rp[0] * r + rp[1] * leg]) / dsq
                u = (rv @ d) * d - rv
        else:
            w = rv - rp / dt
            wl = math.sqrt(w @ w)
            uw = w / wl
            d = np.array([uw[1], -uw[0]])
            u = (r / dt - wl) * uw
        lines.append((vel + resp * u, d))
    return lines


def np_lp1(lines, no, radius, opt, dir_opt):
    p, d = lines[no]
    dot = p @ d
    disc = dot * dot + radius * radius - p @ p
    if disc < 0:
        return None
    s = math.sqrt(disc)
    tl, tr = -dot - s, -dot + s
    for i in range(no):
        den = det(d, lines[i][1])
        num = det(lines[i][1], p - lines[i][0])
        if abs(den) <= EPS:
            if num < 0:
                return None
            continue
        t = num / den
        if den >= 0:
            tr = min(tr, t)
        else:
            tl = max(tl, t)
        if tl > tr:
            return None
    if dir_opt:
        return p + (tr if opt @ d > 0 else tl) * d
    t = d @ (opt - p)
    return p + min(max(t, tl), tr) * d


def np_lp2(lines, radius, opt, dir_opt=False):
    if dir_opt:
        res = opt * radius
    elif opt @ opt > radius * radius:
        res = opt / np.linalg.norm(opt) * radius
    else:
        res = opt.copy()
    for i, (p, d) in enumerate(lines):
        if det(d, p - res) > 0:
            new = np_lp1(lines, i, radius, opt, dir_opt)
            if new is None:
                return i, res
            res = new
    return len(lines), res


def np_lp3(lines, begin, radius, res):
    distance = 0.0
    for i in range(begin, len(lines)):
        pi, di = lines[i]
        if det(di, pi - res) > distance:
            proj = []
            for j in range(i):
                pj, dj = lines[j]
                dt = det(di, dj)
                if abs(dt) <= EPS:
                    if di @ dj > 0:
                        continue
                    pt = 0.5 * (pi + pj)
                else:
                    pt = pi + (det(dj, pi - pj) / dt) * di
                dd = dj - di
                proj.append((pt, dd / np.linalg.norm(dd)))
            keep = res
            fail, new = np_lp2(proj, radius, np.array([-di[1], di[0]]), True)
            res = keep if fail < len(proj) else new
            distance = det(di, pi - res)
    return res


def np_solve(lines, radius, pref):
    fail, res = np_lp2(lines, radius, pref)
    if fail < len(lines):
        res = np_lp3(lines, fail, radius, res)
    return res


def _case(rng, n):
    pos = rng.normal(size=2)
    vel = rng.normal(size=2) * 0.2
    others = [(pos + rng.normal(size=2) * 1.2, rng.normal(size=2) * 0.2) for _ in range(n)]
    pref = rng.normal(size=2) * 0.3
    return pos, vel, others, pref


_solve = jax.jit(lambda *a: rvo.solve(*a))
_lines = jax.jit(rvo.orca_lines, static_argnums=(7,))


def _jax_case(pos, vel, others, pref, r, tau, resp, radius):
    op = jnp.asarray(np.array([o[0] for o in others]), jnp.float32)
    ov = jnp.asarray(np.array([o[1] for o in others]), jnp.float32)
    point, direction = _lines(jnp.asarray(pos, jnp.float32), jnp.asarray(vel, jnp.float32), op, ov,
                              jnp.full(len(others), r, jnp.float32), tau, resp, 1.0)
    v = _solve(point, direction, jnp.ones(len(others), bool), jnp.float32(radius), jnp.asarray(pref, jnp.float32))
    return np.asarray(point), np.asarray(direction), np.asarray(v)


def test_lines_and_velocities_equal_the_numpy_port_on_random_cases():
    rng = np.random.default_rng(0)
    infeasible = 0
    for _ in range(150):
        n = int(rng.integers(1, 7))
        pos, vel, others, pref = _case(rng, n)
        r, tau, resp, radius = 0.55, 5.0, float(rng.choice([0.5, 1.0])), 0.25
        point, direction, v = _jax_case(pos, vel, others, pref, r, tau, resp, radius)
        lines = np_lines(pos, vel, others, r, tau, resp)
        np.testing.assert_allclose(point, np.array([p for p, _ in lines]), atol=1e-4)
        np.testing.assert_allclose(direction, np.array([d for _, d in lines]), atol=1e-4)
        infeasible += np_lp2(lines, radius, pref)[0] < len(lines)
        np.testing.assert_allclose(v, np_solve(lines, radius, pref), atol=2e-4)
    assert 10 <= infeasible <= 140  # both the program and its fallback were exercised


def test_every_returned_velocity_meets_every_half_plane_when_they_can_be_met():
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(150):
        pos, vel, others, pref = _case(rng, int(rng.integers(1, 7)))
        point, direction, v = _jax_case(pos, vel, others, pref, 0.55, 5.0, 1.0, 0.25)
        lines = [(p, d) for p, d in zip(point, direction)]
        if np_lp2(lines, 0.25, pref)[0] < len(lines):
            continue  # infeasible: the fallback minimises the worst violation instead
        checked += 1
        assert np.linalg.norm(v) <= 0.25 + 1e-5
        for p, d in lines:
            assert det(d, v - p) >= -1e-4
        # and it is the allowed velocity nearest the preferred one: no allowed sample is nearer
        s = rng.uniform(-0.25, 0.25, size=(4000, 2))
        s = s[np.linalg.norm(s, axis=1) <= 0.25]
        ok = np.all([(d[0] * (s[:, 1] - p[1]) - d[1] * (s[:, 0] - p[0])) >= 0 for p, d in lines], axis=0)
        if ok.any():
            assert np.linalg.norm(v - pref) <= np.min(np.linalg.norm(s[ok] - pref, axis=1)) + 1e-4
    assert checked >= 40


def test_infeasible_fallback_minimises_the_largest_violation():
    # three half-planes that cannot all be met inside the speed circle: v_y >= 0.2, v_y <= -0.2, v_x >= 0.1
    point = jnp.array([[0.0, 0.2], [0.0, -0.2], [0.1, 0.0]], jnp.float32)
    direction = jnp.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -1.0]], jnp.float32)
    assert int(rvo.linear_program2(point, direction, jnp.ones(3, bool), 0.25, jnp.array([0.3, 0.0]))[0]) < 3
    v = np.asarray(_solve(point, direction, jnp.ones(3, bool), jnp.float32(0.25), jnp.array([0.3, 0.0])))
    # the two opposite planes cannot both be met closer than 0.2 each (at v_y = 0): the optimum
    viol = [-det(d, v - p) for p, d in zip(np.asarray(point), np.asarray(direction))]
    assert abs(v[1]) < 1e-4 and max(viol) <= 0.2 + 1e-4
    lines = list(zip(np.asarray(point, np.float64), np.asarray(direction, np.float64)))
    np.testing.assert_allclose(v, np_solve(lines, 0.25, np.array([0.3, 0.0])), atol=1e-5)


def test_masked_lines_are_ignored():
    point = jnp.array([[5.0, 5.0], [0.0, 0.2]], jnp.float32)  # v_y >= 5 (masked: would forbid all), v_y >= 0.2
    direction = jnp.array([[1.0, 0.0], [1.0, 0.0]], jnp.float32)
    v = np.asarray(_solve(point, direction, jnp.array([False, True]), jnp.float32(0.25), jnp.array([0.0, 0.1])))
    np.testing.assert_allclose(v, [0.0, 0.2], atol=1e-5)


@pytest.mark.parametrize("offset", [0.0, 0.01, 0.2])
def test_two_agents_head_on_pass_without_contact(offset):
    """Both run ORCA (half responsibility each) toward each other's start; they never touch, and
    they pass unless exactly aligned (perfect symmetry deadlocks ORCA, as in RVO2's examples)."""
    r, tau, vmax = 0.55, 10.0, 0.1
    pos = np.array([[0.0, 0.0], [4.0, offset]])
    goals = pos[::-1].copy()
    vel = np.zeros((2, 2))
    min_d = np.inf
    for _ in range(120):
        new = []
        for a in range(2):
            b = 1 - a
            to = goals[a] - pos[a]
            pref = to / max(np.linalg.norm(to), 1e-9) * min(vmax, np.linalg.norm(to))
            _, _, v = _jax_case(pos[a], vel[a], [(pos[b], vel[b])], pref, r, tau, 0.5, vmax)
            new.append(v)
        vel = np.array(new)
        pos = pos + vel
        min_d = min(min_d, np.linalg.norm(pos[0] - pos[1]))
    assert min_d >= r - 1e-3
    if offset > 0:
        assert np.linalg.norm(pos - goals, axis=1).max() < 0.05  # and both arrive


@pytest.mark.parametrize("field,lo,hi", [("time_horizon_steps", 1.0, 1000.0), ("neighbor_dist_m", 0.0, 100.0),
                                         ("radius_margin_m", 0.0, 1.0), ("min_speed_frac", 0.0, 1.0)])
def test_orca_config_takes_its_range_and_refuses_outside_it(field, lo, hi):
    """Each field's range to its ends (both accepted), a value just outside either end and NaN
    refused in one line that names the field and the range; the config is frozen."""
    for v in (lo, hi):
        assert getattr(orca.ORCAConfig(**{field: v}), field) == v
    for v in (lo - 1e-3, hi + 1e-3, float("nan")):
        with pytest.raises(ValueError, match=rf"^orca\.{field} must be in \[{lo}, {hi}\]; got"):
            orca.ORCAConfig(**{field: v})
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(orca.ORCAConfig(), field, lo)


def test_orca_falcon_blend_closed_form():
    from envs.baselines.orca_falcon import blend_heading

    pose = jnp.array([0.0, 0.0, 0.0])
    one = lambda xy, ph, last=True: blend_heading(pose, jnp.bool_(last), jnp.array([xy]), jnp.zeros((1, 2)),
                                                  jnp.array([True]), jnp.float32(ph), 0.208)
    # a standing human 1 m ahead: v = (0.208, 0) + (0.208 - 0.1, 0), clipped to one step: heading 0
    t, active = one([1.0, 0.0], math.pi / 2)
    assert bool(active) and abs(float(t) - 0.2 * math.pi / 2) < 1e-5
    # 3 m away: inactive, the path's heading
    t, active = one([3.0, 0.0], 1.0)
    assert not bool(active) and abs(float(t) - 1.0) < 1e-6
    # the released linear blend of angles, not wrapped: a robot standing still pushed away from a
    # human behind it (velocity heading ~ -0.1), path heading 3.0
    t, _ = one([-1.0, 0.1], 3.0, last=False)
    d = math.hypot(1.0, 0.1)
    v = np.array([-1.0, 0.1]) / d * (0.6 - d) / 4
    vel_heading = math.atan2(v[1], v[0])
    assert abs(float(t) - (0.8 * vel_heading + 0.2 * 3.0)) < 1e-5


# --- the ORCA baseline as a policy: what it derives from the state and the action it picks ---
RES, GRID, FWD, TURN = 0.1, 64, 0.208, 14.3
R_ROBOT, R_HUMAN, SUCCESS = 0.25, 0.3, 0.2


def _open_field(goal):
    """The geodesic field (cells) of an empty room: the straight-line distance to the goal's cell."""
    gr, gc = round(goal[1] / RES), round(goal[0] / RES)
    r, c = np.mgrid[0:GRID, 0:GRID]
    return np.hypot(r - gr, c - gc).astype(np.float32)


def _decoy(hxy, present, valid):
    """A simulator state whose humans are elsewhere (far off, the masks flipped): a policy must
    read the humans from the observation (the tier's), and one that read them from here would
    fail every comparison below."""
    return NS(humans=NS(xy=hxy[::-1] + 40.0, present=~present), ep=NS(human_valid=~valid))


@jax.jit
def _orca_act(field, pose, prev_pose, goal, blocked, hxy, prev_h, present, valid, prev_seen):
    pol = orca.orca(RES, R_ROBOT, R_HUMAN, FWD, TURN, SUCCESS)
    st = {"field": field, "prev_pose": prev_pose, "prev_h": prev_h, "prev_seen": prev_seen}
    obs = {"pose": pose, "goal": goal, "blocked": blocked, "humans_xy": hxy, "humans_valid": present & valid}
    st2, a = pol.act(None, st, obs, _decoy(hxy, present, valid))
    assert set(st2) == set(st)
    return a, st2["prev_pose"], st2["prev_h"], st2["prev_seen"]


def np_path_target(field, pos, goal):
    """A*'s path target in NumPy: 4 steepest 8-neighbour descents from the robot's cell (the first
    of equal neighbours, as argmin), the goal when nearer than 0.8 m; and whether the cell is cut off."""
    r, c = int(np.clip(np.round(pos[1] / RES), 0, GRID - 1)), int(np.clip(np.round(pos[0] / RES), 0, GRID - 1))
    cut_off = field[r, c] > 5e5
    for _ in range(4):
        nb = [(field[min(max(r + dr, 0), GRID - 1), min(max(c + dc, 0), GRID - 1)],
               min(max(r + dr, 0), GRID - 1), min(max(c + dc, 0), GRID - 1)) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
        _, r, c = min(nb, key=lambda t: t[0])
    return (goal if np.linalg.norm(goal - pos) < 0.8 else np.array([c, r]) * RES), cut_off


# RVO2's and the project's documented values (envs/baselines/orca.py), kept here so that a changed
# default fails the comparison below instead of moving both sides
TAU, NEIGHBOR_M, MARGIN_M, MIN_SPEED_FRAC = 10.0, 3.0, 0.05, 0.2


def np_orca_action(field, pose, prev_pose, goal, blocked, hxy, prev_h, present, valid, prev_seen):
    """The baseline's rule in plain NumPy: the robot's and the humans' velocities from the last two
    poses (m per step), a preferred velocity toward the point 4 cells down the field (the goal when
    nearer than 0.8 m) at min(step, distance to goal), RVO2's velocity among the humans within
    neighbor_dist_m, and the action that turns toward that velocity (or toward the path when it is
    under min_speed_frac of a step); a person not observed at the step before (``prev_seen``
    False) stands. Returns (action, margin, regime): margin is how far the case is
    from a threshold that decides it (heading tolerance, speed floor), to skip float32-vs-float64
    ties; regime (moving, avoiding: ORCA's velocity is not the preferred one), None at a stop."""
    pos = pose[:2]
    stg, cut_off = np_path_target(field, pos, goal)
    dist = np.linalg.norm(goal - pos)
    if cut_off or dist <= np.float32(0.9 * SUCCESS):  # (the float32 threshold the policy compares with)
        return 0, np.inf, None
    to = stg - pos
    pref = to / max(np.linalg.norm(to), 1e-9) * min(FWD, dist)
    others = [(hxy[i], hxy[i] - prev_h[i] if prev_seen[i] else np.zeros(2)) for i in range(len(hxy))
              if present[i] and valid[i] and np.linalg.norm(hxy[i] - pos) <= NEIGHBOR_M]
    lines = np_lines(pos, pos - prev_pose[:2], others, R_ROBOT + R_HUMAN + MARGIN_M, TAU, 1.0)
    v = np_solve(lines, FWD, pref)
    speed = np.linalg.norm(v)
    moving = speed >= MIN_SPEED_FRAC * FWD
    aim = math.atan2(v[1], v[0]) if moving else math.atan2(to[1], to[0])
    err = (aim - pose[2] + math.pi) % (2 * math.pi) - math.pi
    margin = min(abs(speed - MIN_SPEED_FRAC * FWD), abs(abs(err) - math.radians(TURN)), abs(err))
    regime = (bool(moving), bool(np.linalg.norm(v - pref) > 1e-3))  # (moving, avoiding someone)
    if moving and abs(err) < math.radians(TURN) and not blocked:
        return 1, margin, regime
    return (2 if err > 0 else 3), margin, regime


def _one(pose, goal, humans=(), blocked=False, prev_pose=None, cut_off=False, just_seen=False):
    """Run the jitted policy on one hand-made case; humans: (xy, velocity m/step, present, valid);
    ``just_seen``: nobody was observed at the step before."""
    pose = np.asarray(pose, np.float32)
    prev = pose - np.array([FWD * math.cos(pose[2]), FWD * math.sin(pose[2]), 0.0], np.float32) \
        if prev_pose is None else np.asarray(prev_pose, np.float32)
    hs = list(humans) + [((9.0, 9.0), (0.0, 0.0), False, False)] * (3 - len(humans))
    hxy = np.array([h[0] for h in hs], np.float32)
    prev_h = hxy - np.array([h[1] for h in hs], np.float32)
    present, valid = np.array([h[2] for h in hs]), np.array([h[3] for h in hs])
    goal = np.asarray(goal, np.float32)
    field = _open_field(goal)
    if cut_off:  # the robot's room unreachable from the goal (path_field's value for it)
        field[:, :20] = 1e6
    prev_seen = np.zeros(3, bool) if just_seen else present & valid
    a, p2, h2, s2 = _orca_act(field, pose, prev, goal, np.bool_(blocked), hxy, prev_h, present, valid, prev_seen)
    ref, _, _ = np_orca_action(field, pose.astype(float), prev.astype(float), goal.astype(float), blocked,
                            hxy.astype(float), prev_h.astype(float), present, valid, prev_seen)
    # the state it keeps is this step's pose and observation (the next step's velocities)
    np.testing.assert_array_equal(np.asarray(p2), pose)
    np.testing.assert_array_equal(np.asarray(h2), hxy)
    np.testing.assert_array_equal(np.asarray(s2), present & valid)
    return int(a), ref


def test_orca_policy_hand_made_cases():
    """Cases with a known action: the sign and units of every velocity the policy derives."""
    F, L, R, S = 1, 2, 3, 0
    here, goal = (1.0, 3.2, 0.0), (5.0, 3.2)
    assert _one(here, goal) == (F, F)  # free way, facing the path
    assert _one((1.0, 3.2, 0.6), goal) == (R, R)  # path to the right of the heading
    assert _one((1.0, 3.2, -0.6), goal) == (L, L)
    assert _one(here, goal, blocked=True) == (R, R)  # facing the path but bumped: turn (err 0 -> right)
    assert _one((4.9, 3.2, 2.0), goal) == (S, S)  # within 0.9 x success of the goal
    assert _one(here, goal, cut_off=True) == (S, S)  # no path to the goal
    # the stop radius, 0.9 x success = 0.18 m, inclusive (0.18 - 0.0 is 0.18 in float32)
    just_out = float(np.nextafter(np.float32(0.18), np.float32(1.0)))
    assert (_one((0.0, 3.2, 0.0), (0.18, 3.2)), _one((0.0, 3.2, 0.0), (just_out, 3.2))) == ((S, S), (F, F))
    # a person 1 m ahead walking at the robot (0.1 m/step): the robot leaves the line
    head_on = _one(here, goal, [((2.0, 3.22), (-0.1, 0.0), True, True)])
    assert head_on[0] in (L, R) and head_on[0] == head_on[1]
    # the same person walking away faster than the robot: nothing to avoid (a sign error in the
    # humans' velocity would make this the head-on case)
    assert _one(here, goal, [((2.0, 3.22), (0.3, 0.0), True, True)]) == (F, F)
    # ... unless it was not observed at the step before (just in view, a new track): one
    # observation gives no velocity, so it stands 1 m ahead, in the way
    first = _one(here, goal, [((2.0, 3.22), (0.3, 0.0), True, True)], just_seen=True)
    assert first[0] in (L, R) and first[0] == first[1]
    # ... and the robot's own velocity: standing still (prev pose = pose), a person 1 m ahead
    # walking away at 0.1 m/step is no threat; seen as backing into it (a sign error) it would be
    assert _one(here, goal, [((2.0, 3.22), (0.1, 0.0), True, True)], prev_pose=here) == (F, F)
    # the head-on person ignored when absent or not one of the episode's humans
    for present, valid in [(False, True), (True, False)]:
        assert _one(here, goal, [((2.0, 3.22), (-0.1, 0.0), present, valid)]) == (F, F)
    # beyond neighbor_dist_m (3 m) a fast walker at the robot is ignored; inside it, avoided
    assert _one(here, goal, [((4.05, 3.22), (-0.3, 0.0), True, True)]) == (F, F)
    near = _one(here, goal, [((3.9, 3.22), (-0.3, 0.0), True, True)])
    assert near[0] in (L, R) and near[0] == near[1]
    # ... inclusive: exactly 3 m ahead (4.0 - 1.0 in float32) avoided, the next float32 ignored
    edge = [_one(here, goal, [((x, 3.2), (-0.3, 0.0), True, True)])
            for x in (4.0, float(np.nextafter(np.float32(4.0), np.float32(5.0))))]
    assert edge[0][0] in (L, R) and edge[0][0] == edge[0][1] and edge[1] == (F, F)


def test_orca_policy_equals_the_numpy_rule_on_random_cases():
    """Random robots, goals and three humans each (positions within 3.5 m, velocities up to 0.3
    m/step, some absent or not the episode's): the same action as the NumPy rule, and every action
    and both speed regimes (moving, waiting) occur."""
    rng = np.random.default_rng(7)
    n = 300
    pose = np.column_stack([rng.uniform(1.5, 4.9, n), rng.uniform(1.5, 4.9, n), rng.uniform(-np.pi, np.pi, n)])
    goal = rng.uniform(0.5, 5.9, (n, 2))
    goal[:20] = pose[:20, :2] + rng.normal(size=(20, 2)) * 0.15  # some at the goal
    # some just beyond the stop radius (the preferred speed is the distance, under a step), with a
    # person close by walking at the robot (so that the speed changes ORCA's answer)
    ang, d = rng.uniform(-np.pi, np.pi, 60), rng.uniform(0.185, 0.205, 60)
    goal[20:80] = pose[20:80, :2] + d[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    pose[20:80, 2] = ang + rng.uniform(-0.4, 0.4, 60)  # facing about the goal: forward or turn is at stake
    prev = pose - np.column_stack([rng.uniform(-0.05, FWD, n)[:, None] * np.column_stack(
        [np.cos(pose[:, 2]), np.sin(pose[:, 2])]), np.zeros(n)])
    hxy = pose[:, None, :2] + rng.uniform(-3.5, 3.5, (n, 3, 2))
    hv = rng.uniform(-0.3, 0.3, (n, 3, 2))
    hxy[20:80, 0] = pose[20:80, :2] + rng.uniform(0.5, 0.9, 60)[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    hv[20:80, 0] = -(hxy[20:80, 0] - pose[20:80, :2]) * 0.2 + rng.normal(size=(60, 2)) * 0.03
    present, valid = rng.random((n, 3)) < 0.85, rng.random((n, 3)) < 0.9
    prev_seen = rng.random((n, 3)) < 0.8  # the others just came into view
    blocked = rng.random(n) < 0.1
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    fields = np.stack([_open_field(g) for g in goal.astype(np.float32)])
    got, _, _, _ = jax.vmap(_orca_act)(f32(fields), f32(pose), f32(prev), f32(goal), jnp.asarray(blocked),
                                       f32(hxy), f32(hxy - hv), jnp.asarray(present), jnp.asarray(valid),
                                       jnp.asarray(prev_seen))
    got = np.asarray(got)
    p32 = lambda x: np.asarray(x, np.float32).astype(float)  # noqa: E731  (the inputs the policy saw)
    seen, regimes = set(), set()
    checked = 0
    for i in range(n):
        ref, margin, regime = np_orca_action(fields[i], p32(pose[i]), p32(prev[i]), p32(goal[i]), blocked[i],
                                     p32(hxy[i]), p32(hxy[i] - hv[i]), present[i], valid[i], prev_seen[i])
        if margin < 1e-3:
            continue
        checked += 1
        assert got[i] == ref, (i, got[i], ref)
        seen.add(ref)
        regimes.add(regime)
    # every action; moving and waiting; ORCA's velocity both the preferred one and a deviation
    assert checked >= 280 and seen == {0, 1, 2, 3}
    assert regimes == {None, (True, True), (True, False), (False, True)}, regimes


@jax.jit
def _falcon_act(field, pose, last, goal, hxy, prev_h, present, valid, prev_seen=None):
    from envs.baselines.orca_falcon import orca_falcon

    pol = orca_falcon(RES, R_ROBOT, FWD, TURN, SUCCESS)
    seen = present & valid
    st = {"field": field, "prev_h": prev_h, "prev_seen": seen if prev_seen is None else prev_seen, "last": last}
    obs = {"pose": pose, "goal": goal, "humans_xy": hxy, "humans_valid": seen}
    st2, a = pol.act(None, st, obs, _decoy(hxy, present, valid))
    assert set(st2) == set(st)
    return a, st2["prev_h"], st2["last"], st2["prev_seen"]


def _falcon_one(human=None, robot=(1.0, 3.2, 0.0), goal=(5.0, 3.2), field=None, just_seen=False):
    """The benchmark ORCA's action on one hand-made case: the robot after a forward step, one
    person (xy, previous xy) or nobody; the empty room's field unless one is given; ``just_seen``:
    the person was not observed at the step before."""
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    g = np.float32(goal)
    hxy, prev = (human if human else ((9.0, 9.0), (9.0, 9.0)))
    present = jnp.array([human is not None, False, False])
    return int(_falcon_act(f32(_open_field(g) if field is None else field), f32(robot), jnp.int32(1), f32(g),
                           f32([hxy] * 3), f32([prev] * 3), present, jnp.ones(3, bool),
                           jnp.zeros(3, bool) if just_seen else present)[0])


def np_falcon_action(field, pose, last, goal, hxy, prev_h, present, valid, prev_seen):
    """The benchmark's ORCA step in plain NumPy (the module docstring's rule): (action, margin); a
    person not observed at the step before stands."""
    pos = pose[:2]
    stg, cut_off = np_path_target(field, pos, goal)
    dist = np.linalg.norm(goal - pos)
    if cut_off or dist <= np.float32(0.9 * SUCCESS):  # (the float32 threshold the policy compares with)
        return 0, np.inf
    path_heading = math.atan2(stg[1] - pos[1], stg[0] - pos[0])
    v_robot = (FWD if last == 1 else 0.0) * np.array([math.cos(pose[2]), math.sin(pose[2])])
    near = [i for i in range(len(hxy)) if present[i] and valid[i]]
    ds = {i: np.linalg.norm(hxy[i] - pos) for i in near}
    target = path_heading
    if any(d <= 2.0 for d in ds.values()):
        hvel = {i: hxy[i] - prev_h[i] if prev_seen[i] else np.zeros(2) for i in near}
        terms = [(v_robot - hvel[i]) + (hxy[i] - pos) / ds[i] * (0.6 - ds[i]) / 4.0 for i in near if ds[i] > 0.6]
        v = v_robot + (np.sum(terms, 0) / len(terms) if terms else 0.0)
        if np.linalg.norm(v) > FWD:
            v = v / np.linalg.norm(v) * FWD
        target = 0.8 * math.atan2(v[1], v[0]) + 0.2 * path_heading
    err = (target - pose[2] + math.pi) % (2 * math.pi) - math.pi
    margin = min(abs(abs(err) - math.radians(TURN)), abs(err))
    if abs(err) < math.radians(TURN):
        return 1, margin
    return (2 if err > 0 else 3), margin


def test_orca_falcon_policy_equals_the_numpy_rule_on_random_cases():
    """The benchmark's ORCA as a policy (what it derives from the state: the humans' velocities from
    the last two positions, who counts, the robot's velocity from its last action) against the
    NumPy rule: 300 random cases with three humans each, humans mostly within the 2 m that turns
    the blend on; and a hand-made pair where only the sign of the humans' velocity decides."""
    rng = np.random.default_rng(11)
    n = 300
    pose = np.column_stack([rng.uniform(1.5, 4.9, n), rng.uniform(1.5, 4.9, n), rng.uniform(-np.pi, np.pi, n)])
    goal = rng.uniform(0.5, 5.9, (n, 2))
    goal[:20] = pose[:20, :2] + rng.normal(size=(20, 2)) * 0.15
    # half of them facing about the goal, so that forward or turn is at stake
    to_goal = np.arctan2(goal[150:, 1] - pose[150:, 1], goal[150:, 0] - pose[150:, 0])
    pose[150:, 2] = to_goal + rng.uniform(-0.5, 0.5, n - 150)
    last = rng.integers(0, 4, n)
    hxy = pose[:, None, :2] + rng.uniform(-2.5, 2.5, (n, 3, 2))
    hv = rng.uniform(-0.3, 0.3, (n, 3, 2))
    present, valid = rng.random((n, 3)) < 0.85, rng.random((n, 3)) < 0.9
    prev_seen = rng.random((n, 3)) < 0.8  # the others just came into view
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    fields = np.stack([_open_field(g) for g in goal.astype(np.float32)])
    got, h2, last2, seen2 = jax.vmap(_falcon_act)(f32(fields), f32(pose), jnp.asarray(last, jnp.int32), f32(goal),
                                                  f32(hxy), f32(hxy - hv), jnp.asarray(present), jnp.asarray(valid),
                                                  jnp.asarray(prev_seen))
    got = np.asarray(got)
    np.testing.assert_array_equal(np.asarray(last2), got)  # it remembers the action it took
    np.testing.assert_array_equal(np.asarray(h2), np.asarray(f32(hxy)))
    np.testing.assert_array_equal(np.asarray(seen2), present & valid)  # and whom it observed
    p32 = lambda x: np.asarray(x, np.float32).astype(float)  # noqa: E731
    checked, seen = 0, set()
    for i in range(n):
        ref, margin = np_falcon_action(fields[i], p32(pose[i]), last[i], p32(goal[i]), p32(hxy[i]),
                                       p32(hxy[i] - hv[i]), present[i], valid[i], prev_seen[i])
        if margin < 1e-3:
            continue
        checked += 1
        seen.add(ref)
        assert got[i] == ref, (i, got[i], ref)
    assert checked >= 280 and seen == {0, 1, 2, 3}
    # a person 1 m ahead and 0.3 m to the left crossing at 0.2 m/step: walking left (+y), the blend
    # steers the robot right, behind them (its velocity minus theirs); walking right, left. A sign
    # error in the humans' velocity swaps the two
    one = lambda vy: _falcon_one(((2.0, 3.5), (2.0, 3.5 - vy)))  # noqa: E731
    assert (one(0.2), one(-0.2)) == (3, 2)  # (RIGHT, LEFT)
    # ... just seen (no velocity from one observation): standing 1 m ahead and 0.3 m to the left,
    # they only push the target heading 4.7 degrees right, under a turn step: forward either way
    assert [_falcon_one(((2.0, 3.5), (2.0, 3.5 - vy)), just_seen=True) for vy in (0.2, -0.2)] == [1, 1]
    # the blend's reach, 2 m, inclusive: a person exactly 2 m ahead crossing at 0.3 m/step turns the
    # robot (right, behind them); 2.1 m ahead, the path alone (forward)
    at = lambda x: _falcon_one(((x, 3.2), (x, 2.9)))  # noqa: E731
    assert (at(3.0), at(3.1)) == (3, 1)
    # only people farther than the combined radius (0.6 m) count: one exactly 0.6 m ahead (1.6 - 1.0
    # is 0.6 in float32) crossing is ignored (forward); 0.7 m ahead, avoided
    assert (at(1.6), at(1.7)) == (1, 3)
    # the stop radius, 0.9 x success = 0.18 m, inclusive
    for gx, want in [(0.18, 0), (float(np.nextafter(np.float32(0.18), np.float32(1.0))), 1)]:
        assert _falcon_one(robot=(0.0, 3.2, 0.0), goal=(gx, 3.2)) == want
    cut = _open_field(np.float32([5.0, 3.2]))
    cut[:, :20] = 1e6  # the robot's room unreachable: stop
    assert _falcon_one(field=cut) == 0


def test_both_orca_policies_start_from_the_first_observation():
    """init: the A* field on the true map inflated by the robot's radius (+0.1 m), and the first
    observation as the previous one (so the first step sees everyone standing still, the robot
    too); the benchmark's ORCA starts as after a stop (no forward velocity of its own)."""
    from envs.baselines.astar import path_field
    from envs.baselines.orca_falcon import orca_falcon

    goal = np.float32([5.0, 3.2])
    wall = np.zeros((GRID, GRID), bool)
    wall[10:50, 30] = True  # a wall across most of the room: the robot's radius decides the gap
    rr, cc = np.nonzero(wall)
    r, c = np.mgrid[0:GRID, 0:GRID]
    clear = np.min(np.hypot(r[..., None] - rr, c[..., None] - cc), -1).astype(np.float32) * RES
    sim = NS(ep=NS(clear_m=jnp.asarray(clear), goal_field=jnp.asarray(_open_field(goal)),
                   human_valid=jnp.ones(3, bool)),
             humans=NS(xy=jnp.asarray([[2.0, 3.0], [3.5, 1.0], [4.0, 5.0]], jnp.float32), present=jnp.ones(3, bool)))
    # the observed humans (a tier's: elsewhere than the simulator holds them, one not observed)
    obs = {"pose": jnp.asarray([1.0, 3.2, 0.3], jnp.float32), "goal": jnp.asarray(goal), "blocked": jnp.bool_(False),
           "humans_xy": sim.humans.xy + 0.5, "humans_valid": jnp.array([True, False, True])}
    want_field = np.asarray(path_field(sim, RES, R_ROBOT))
    assert not np.array_equal(want_field, np.asarray(path_field(sim, RES, R_ROBOT + 0.3)))  # the radius matters here
    st = orca.orca(RES, R_ROBOT, R_HUMAN, FWD, TURN, SUCCESS).init(None, obs, sim)
    assert set(st) == {"field", "prev_pose", "prev_h", "prev_seen"}
    np.testing.assert_array_equal(np.asarray(st["field"]), want_field)
    np.testing.assert_array_equal(np.asarray(st["prev_pose"]), np.asarray(obs["pose"]))
    np.testing.assert_array_equal(np.asarray(st["prev_h"]), np.asarray(obs["humans_xy"]))
    np.testing.assert_array_equal(np.asarray(st["prev_seen"]), np.asarray(obs["humans_valid"]))
    fpol = orca_falcon(RES, R_ROBOT, FWD, TURN, SUCCESS)
    assert fpol.reads_depth is False  # it runs without the camera
    fst = fpol.init(None, obs, sim)
    assert set(fst) == {"field", "prev_h", "prev_seen", "last"} and int(fst["last"]) == 0  # STOP
    np.testing.assert_array_equal(np.asarray(fst["field"]), want_field)
    np.testing.assert_array_equal(np.asarray(fst["prev_h"]), np.asarray(obs["humans_xy"]))
    np.testing.assert_array_equal(np.asarray(fst["prev_seen"]), np.asarray(obs["humans_valid"]))
    # each step hands the next the state it started from: the same keys, the field unchanged
    for pol, s0 in [(orca.orca(RES, R_ROBOT, R_HUMAN, FWD, TURN, SUCCESS), st), (fpol, fst)]:
        s1, _ = pol.act(None, s0, obs, sim)
        assert set(s1) == set(s0)
        np.testing.assert_array_equal(np.asarray(s1["field"]), want_field)


def test_orca_make_reads_the_env_and_shares_avoidance_only_with_reacting_humans():
    """``make(env)``: the env's robot and human radii, step, turn and success radius, and the
    robot's share of each avoidance: all of it when the humans ignore the robot (RVO2's
    responsibility 1), half when they react. Checked against direct constructions on the same
    random cases, on which the two shares choose different actions."""
    def env(react):
        return NS(res=RES, cfg=NS(robot=NS(radius_m=R_ROBOT, forward_m=FWD, turn_deg=TURN), success_m=SUCCESS,
                                  humans=NS(radius_m=R_HUMAN, react_to_robot=react)))

    def runner(pol):
        def one(field, pose, prev_pose, goal, hxy, prev_h):
            every = jnp.ones(3, bool)
            st = {"field": field, "prev_pose": prev_pose, "prev_h": prev_h, "prev_seen": every}
            obs = {"pose": pose, "goal": goal, "blocked": jnp.bool_(False), "humans_xy": hxy, "humans_valid": every}
            return pol.act(None, st, obs, _decoy(hxy, every, every))[1]
        return jax.jit(jax.vmap(one))

    rng = np.random.default_rng(5)
    n = 200
    pose = np.column_stack([rng.uniform(2.0, 4.4, n), rng.uniform(2.0, 4.4, n), np.zeros(n)])
    goal = pose[:, :2] + np.column_stack([rng.uniform(1.0, 1.5, n), rng.normal(size=n) * 0.1])
    pose[:, 2] = rng.uniform(-0.3, 0.3, n)
    prev = pose - np.column_stack([FWD * np.cos(pose[:, 2]), FWD * np.sin(pose[:, 2]), np.zeros(n)])
    # one person 0.7-1.5 m ahead walking at the robot; the other two beyond the 3 m neighbourhood
    hxy = np.repeat(pose[:, None, :2] + [[5.0, 5.0]], 3, 1)
    hxy[:, 0] = pose[:, :2] + np.column_stack([rng.uniform(0.7, 1.5, n), rng.normal(size=n) * 0.3])
    hv = np.zeros((n, 3, 2))
    hv[:, 0] = np.column_stack([rng.uniform(-0.2, 0.0, n), rng.normal(size=n) * 0.05])
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    args = (f32(np.stack([_open_field(g) for g in goal.astype(np.float32)])), f32(pose), f32(prev), f32(goal),
            f32(hxy), f32(hxy - hv))
    full = np.asarray(runner(orca.orca(RES, R_ROBOT, R_HUMAN, FWD, TURN, SUCCESS, responsibility=1.0))(*args))
    half = np.asarray(runner(orca.orca(RES, R_ROBOT, R_HUMAN, FWD, TURN, SUCCESS, responsibility=0.5))(*args))
    assert (full != half).sum() >= 10  # the cases tell the two shares apart
    np.testing.assert_array_equal(np.asarray(runner(orca.make(env(False)))(*args)), full)
    np.testing.assert_array_equal(np.asarray(runner(orca.make(env(True)))(*args)), half)
    assert orca.make(env(False)).reads_depth is False  # it runs without the camera

    # the benchmark's ORCA reads the same fields
    from envs.baselines import orca_falcon as of

    def frunner(pol):
        def one(field, pose, goal, hxy, prev_h):
            every = jnp.ones(3, bool)
            st = {"field": field, "prev_h": prev_h, "prev_seen": every, "last": jnp.int32(1)}
            obs = {"pose": pose, "goal": goal, "humans_xy": hxy, "humans_valid": every}
            return pol.act(None, st, obs, _decoy(hxy, every, every))[1]
        return jax.jit(jax.vmap(one))

    fargs = (args[0], args[1], args[3], args[4], args[5])
    np.testing.assert_array_equal(np.asarray(frunner(of.make(env(False)))(*fargs)),
                                  np.asarray(frunner(of.orca_falcon(RES, R_ROBOT, FWD, TURN, SUCCESS))(*fargs)))
