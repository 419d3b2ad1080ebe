"""The human-blind A* baseline (envs/baselines/astar.py) against a NumPy rule written from its
docstring on random cases, its path field on hand-built rooms, and ``make``'s reading of the env.
Fake simulator states (only the fields A* reads): tiny programs, no environment compiled."""

import math
from types import SimpleNamespace as NS

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from skimage.measure import label

from envs.baselines import astar as A
from sncore.actions import FORWARD, LEFT, RIGHT, STOP

RES, N = 0.1, 40
SUCCESS = 0.2


def np_target(field, pos, goal, n=4):
    """n steepest 8-neighbour descents from the robot's cell (the first of equal neighbours, in
    row-major order, as argmin); the goal itself when nearer than 2 x 0.4 m."""
    r = int(np.clip(np.round(pos[1] / RES), 0, N - 1))
    c = int(np.clip(np.round(pos[0] / RES), 0, N - 1))
    for _ in range(n):
        nb = [(field[min(max(r + dr, 0), N - 1), min(max(c + dc, 0), N - 1)], min(max(r + dr, 0), N - 1),
               min(max(c + dc, 0), N - 1)) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
        _, r, c = min(nb, key=lambda t: t[0])
    return goal if np.linalg.norm(goal - pos) < 0.8 else np.array([c, r], float) * RES


def np_act(field, goal_field, pose, goal, blocked, last, alt, forced, turn_deg):
    """(action, alt, margin): forward when the heading error to the target is under turn_deg and the
    last step was not blocked, else a turn toward it; forward after three alternating turns
    (forced); stop within 0.9 success_m of the goal or where the goal is cut off. ``margin``: how
    far the error is from the tolerance (cases within float32 of it are skipped)."""
    pos = pose[:2]
    stg = np_target(field, pos, goal)
    dist = np.linalg.norm(goal - pos)
    err = (math.atan2(stg[1] - pos[1], stg[0] - pos[0]) - pose[2] + math.pi) % (2 * math.pi) - math.pi
    a = FORWARD if abs(err) < math.radians(turn_deg) and not blocked else (LEFT if err > 0 else RIGHT)
    if forced and alt >= 3:
        a = FORWARD
    r, c = int(np.clip(np.round(pos[1] / RES), 0, N - 1)), int(np.clip(np.round(pos[0] / RES), 0, N - 1))
    if dist <= np.float32(0.9 * SUCCESS) or goal_field[r, c] > 5e5:
        a = STOP
    if a in (LEFT, RIGHT):
        alt = alt + 1 if last in (LEFT, RIGHT) and a != last else 1
    else:
        alt = 0
    margin = min(abs(abs(err) - math.radians(turn_deg)), abs(err), abs(dist - 0.9 * SUCCESS), abs(dist - 0.8))
    return a, alt, margin


@pytest.mark.parametrize("forced,turn_deg", [(False, 15.0), (True, 4.77)])
def test_astar_act_equals_the_numpy_rule_on_random_cases(forced, turn_deg):
    pol = A.astar(RES, 0.25, SUCCESS, turn_deg, forced_forward=forced)
    act = jax.jit(lambda st, obs, gf: pol.act(None, st, obs, NS(ep=NS(goal_field=gf))))
    rng = np.random.default_rng(int(turn_deg * 10) + forced)
    yy, xx = np.mgrid[:N, :N]
    seen, skipped = set(), 0
    for i in range(300):
        goal = rng.uniform(0.2, (N - 1) * RES - 0.2, 2)
        field = (np.hypot(xx - goal[0] / RES, yy - goal[1] / RES) + rng.uniform(0, 3, (N, N))).astype(np.float32)
        if i % 2:  # whole cells: many equal neighbours, so the descent's order of ties decides
            field = np.maximum(np.abs(xx - round(goal[0] / RES)), np.abs(yy - round(goal[1] / RES))).astype(np.float32)
        goal_field = field.copy()
        if i % 10 == 0:  # cut off
            goal_field[:] = 1e6
        near = i % 7 == 0  # near the goal: the goal as the target, and the stop radius
        pos = goal + rng.uniform(-0.3, 0.3, 2) if near else rng.uniform(-0.2, N * RES + 0.2, 2)  # edges too
        pose = np.array([*pos, rng.uniform(-math.pi, math.pi)], np.float32)
        goal = goal.astype(np.float32)
        blocked, last, alt = bool(rng.random() < 0.2), int(rng.integers(0, 4)), int(rng.integers(0, 5))
        want, want_alt, margin = np_act(field, goal_field, pose.astype(float), goal.astype(float), blocked, last, alt,
                                        forced, turn_deg)
        if margin < 1e-4:
            skipped += 1
            continue
        st = {"field": jnp.asarray(field), "last": jnp.int32(last), "alt": jnp.int32(alt)}
        obs = {"pose": jnp.asarray(pose), "goal": jnp.asarray(goal), "blocked": jnp.bool_(blocked)}
        st2, a = act(st, obs, jnp.asarray(goal_field))
        assert (int(a), int(st2["alt"]), int(st2["last"])) == (want, want_alt, want), i
        np.testing.assert_array_equal(np.asarray(st2["field"]), field)
        seen.add(want)
    assert skipped <= 5 and seen == {STOP, FORWARD, LEFT, RIGHT}


def _room(occ):
    """clear_m (m, exact to the nearest occupied cell centre) and a goal field of an occupancy."""
    rr, cc = np.nonzero(occ)
    r, c = np.mgrid[:occ.shape[0], :occ.shape[1]]
    return (np.min(np.hypot(r[..., None] - rr, c[..., None] - cc), -1) * RES).astype(np.float32)


def test_path_field_keeps_the_radius_plus_margin_and_falls_back_where_that_closes_a_passage():
    occ = np.zeros((N, N), bool)
    occ[0] = occ[-1] = occ[:, 0] = occ[:, -1] = True
    occ[:, 20] = True
    occ[18:23, 20] = False  # a door 5 cells (0.5 m) wide: centre clearance 0.3 m
    clear = _room(occ)
    goal_field = np.where(occ, 1e6, np.hypot(*np.mgrid[:N, :N] - np.array([20, 30])[:, None, None])).astype(np.float32)
    goal_field[20, 30] = 0.0
    sim = NS(ep=NS(clear_m=jnp.asarray(clear), goal_field=jnp.asarray(goal_field)))
    for radius, extra in [(0.1, 0.0), (0.15, 0.1), (0.25, 0.1), (0.1, 0.3)]:
        f = np.asarray(A.path_field(sim, RES, radius, extra))
        walk = clear - 1.4143 * RES >= radius + extra  # the docstring's inflation (inclusive)
        lab = label(walk, connectivity=1)
        reach = (lab == lab[20, 30]) & walk if walk[20, 30] else np.zeros_like(walk)
        # reached cells: their geodesic distance (finite, at least the straight line to the goal)
        assert np.all(f[reach] < 5e5) and np.all(f[reach] >= np.hypot(*np.nonzero(reach) - np.array([[20], [30]])) - 1e-3)
        # the rest: the plain field raised by 1e4
        np.testing.assert_array_equal(f[~reach], goal_field[~reach] + np.float32(1e4))
        door_open = bool(reach[20, 5])
        assert door_open == (0.3 - 1.4143 * RES >= radius + extra), (radius, extra)
    # the ORCA baselines call it without a margin: the default is the documented 0.1 m
    np.testing.assert_array_equal(np.asarray(A.path_field(sim, RES, 0.15)), np.asarray(A.path_field(sim, RES, 0.15, 0.1)))
    assert not np.array_equal(np.asarray(A.path_field(sim, RES, 0.15)), np.asarray(A.path_field(sim, RES, 0.15, 0.0)))
    # the inflation's edge exactly: the least float32 clearance the float32 test admits is walkable
    # (reached: a geodesic value), the one below it is not (the raised plain field)
    c, t = np.float32(1.4143 * RES), np.float32(0.25 + 0.1)
    th = np.float32(t + c)
    while th - c >= t:
        th = np.nextafter(th, np.float32(0))
    while not th - c >= t:
        th = np.nextafter(th, np.float32(1))
    c2 = np.full((N, N), 1.0, np.float32)
    c2[10, 10], c2[10, 11] = th, np.nextafter(th, np.float32(0))
    gf = np.full((N, N), 5.0, np.float32)
    gf[20, 20] = 0.0
    f2 = np.asarray(A.path_field(NS(ep=NS(clear_m=jnp.asarray(c2), goal_field=jnp.asarray(gf))), RES, 0.25, 0.1))
    assert f2[10, 10] < 100.0 and f2[10, 11] == np.float32(5.0 + 1e4)


def test_make_reads_the_robot_the_tolerance_and_forced_forward_from_the_env():
    def env(tol, forced, turn=14.3):
        return NS(res=RES, cfg=NS(robot=NS(radius_m=0.3, turn_deg=turn), success_m=SUCCESS,
                                  astar_tolerance_deg=tol, astar_forced_forward=forced))

    yy, xx = np.mgrid[:N, :N]
    field = jnp.asarray(np.hypot(xx - 30, yy - 20).astype(np.float32))
    sim = NS(ep=NS(goal_field=field))
    obs = {"pose": jnp.asarray([1.0, 2.0, math.radians(10.0)]), "goal": jnp.asarray([3.0, 2.0]),
           "blocked": jnp.bool_(False)}
    st = {"field": field, "last": jnp.int32(LEFT), "alt": jnp.int32(3)}
    # 10 degrees off the path: forward under a 15 degree tolerance, a turn under the robot's 4.77
    assert int(A.make(env(15.0, False, 4.77)).act(None, st, obs, sim)[1]) == FORWARD
    assert int(A.make(env(0.0, False, 4.77)).act(None, st, obs, sim)[1]) == RIGHT  # 0: the robot's turn step
    assert int(A.make(env(0.0, True, 4.77)).act(None, st, obs, sim)[1]) == FORWARD  # forced after 3 alternations
    assert int(A.make(env(0.0, False, 14.3)).act(None, st, obs, sim)[1]) == FORWARD
    # the radius: init's field is path_field's with the env's robot radius
    occ = np.zeros((N, N), bool)
    occ[:, 20] = True
    occ[17:24, 20] = False
    clear = _room(occ)
    sim2 = NS(ep=NS(clear_m=jnp.asarray(clear), goal_field=field))
    got = np.asarray(A.make(env(0.0, False)).init(None, obs, sim2)["field"])
    np.testing.assert_array_equal(got, np.asarray(A.path_field(sim2, RES, 0.3, 0.1)))
    assert not np.array_equal(got, np.asarray(A.path_field(sim2, RES, 0.25, 0.1)))
    st0 = A.make(env(0.0, False)).init(None, obs, sim2)
    assert int(st0["last"]) == STOP and int(st0["alt"]) == 0
    # human-blind on the true map: no depth image (the pool renders none for it)
    assert not A.make(env(0.0, False)).reads_depth and not A.astar(RES).reads_depth


def test_path_target_defaults_to_0_4_m_and_looks_at_least_one_cell_ahead():
    """The ORCA baselines call path_target without a lookahead: 0.4 m (4 cells here) down the
    path, the goal itself within 0.8 m; a lookahead under half a cell still looks one cell ahead."""
    yy, xx = np.mgrid[:N, :N]
    field = jnp.asarray(np.hypot(xx - 35, yy - 20).astype(np.float32))
    goal = jnp.asarray([3.5, 2.0])
    for x, want in [(1.0, (1.4, 2.0)), (2.2, (2.6, 2.0)), (2.75, (3.5, 2.0))]:  # 0.75 m from the goal: the goal
        pose = jnp.asarray([x, 2.0, 0.0])
        stg, cut = A.path_target(field, pose, goal, RES)
        np.testing.assert_allclose(np.asarray(stg), want, atol=1e-6)
        np.testing.assert_array_equal(np.asarray(stg), np.asarray(A.path_target(field, pose, goal, RES, 0.4)[0]))
        assert not bool(cut)
    stg, _ = A.path_target(field, jnp.asarray([1.0, 2.0, 0.0]), goal, RES, 0.03)
    np.testing.assert_allclose(np.asarray(stg), [1.1, 2.0], atol=1e-6)
    cut_field = field.at[20, 10].set(1e6 + 1e4)  # path_field's value for a cut-off cell
    assert bool(A.path_target(cut_field, jnp.asarray([1.0, 2.0, 0.0]), goal, RES)[1])
