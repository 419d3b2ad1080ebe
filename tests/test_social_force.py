"""The social force human model (Helbing & Molnar 1995) against a NumPy reference written from
the paper's formulas (finite-difference gradients), and on hand-built cases: two people head-on, a
wall, a door; the invariants (nobody in a wall, bodies never overlap)."""

import math
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import humans as H
from envs.config import HumanConfig
from envs.geometry import clearance

RES = 0.05


def ref_b(r, s, e):
    """2 b = sqrt((|r| + |r - s e|)^2 - s^2) (HM95, eq. 4)."""
    a, q = np.linalg.norm(r), np.linalg.norm(r - s * e)
    return 0.5 * math.sqrt(max((a + q) ** 2 - s * s, 0.0))


def ref_pair_force(r, s, e, h=1e-4):
    """-grad_r V0 exp(-b / sigma) by central differences, in float64."""
    V = lambda rr: 2.1 * math.exp(-ref_b(rr, s, e) / 0.3)  # noqa: E731
    g = np.array([(V(r + d) - V(r - d)) / (2 * h) for d in (np.array([h, 0.0]), np.array([0.0, h]))])
    return -g


def test_exp_neg_matches_exp_to_two_ulp_and_ends_at_zero():
    x = np.concatenate([np.linspace(0, 20, 4001), [0.0, 1e-7, 88.0, 1e4]]).astype(np.float32)
    got = np.asarray(jax.jit(H.exp_neg)(x))
    want = np.exp(-np.minimum(x.astype(np.float64), 80.0))
    ulp = np.spacing(want.astype(np.float32)).astype(np.float64)
    assert np.all(np.abs(got - want) <= 2 * ulp)
    assert got[0] == 1.0 and got[-1] < 1e-34


@pytest.mark.parametrize("seed", range(3))
def test_pair_force_is_the_gradient_of_the_published_potential(seed):
    rng = np.random.default_rng(seed)
    r = rng.uniform(-1.5, 1.5, (64, 2))
    r = r[np.linalg.norm(r, axis=1) > 0.2]
    s = rng.uniform(0.0, 2.5, len(r))  # v dt_b: up to 1.25 m/s for 2 s
    ang = rng.uniform(-np.pi, np.pi, len(r))
    e = np.stack([np.cos(ang), np.sin(ang)], 1)
    got = np.asarray(jax.jit(H.sf_pair_force)(jnp.asarray(r, jnp.float32), jnp.asarray(s, jnp.float32),
                                               jnp.asarray(e, jnp.float32)))
    want = np.stack([ref_pair_force(r[k], s[k], e[k]) for k in range(len(r))])
    np.testing.assert_allclose(got, want, rtol=2e-3, atol=1e-4)
    # it pushes a away from b: the force has a positive component along r
    assert np.all(np.sum(got * r, 1) > 0)


def _world(walls=None, n=2, speed=0.0833):
    """An open 6.4 m square (walls only where ``walls`` bool[128, 128] says), n humans."""
    occ = np.zeros((128, 128), bool) if walls is None else walls
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    ep = types.SimpleNamespace(clear_m=clearance(jnp.asarray(occ), RES), human_speed=jnp.full(n, speed, jnp.float32))
    return ep, occ


def _walk(ep, xy0, goals, steps, robot=(-10.0, -10.0), hc=None):
    """Each human walks straight at its goal (the route's step), under the social force step."""
    hc = hc or HumanConfig(avoidance="social_force")
    N = len(xy0)
    valid = jnp.ones(N, bool)
    robot = jnp.asarray(robot, jnp.float32)
    goals = jnp.asarray(goals, jnp.float32)

    def step(carry, _):
        xy, vel = carry
        d = goals - xy
        dist = jnp.linalg.norm(d, axis=1, keepdims=True)
        prop = xy + d / jnp.maximum(dist, 1e-9) * jnp.minimum(dist, ep.human_speed[:, None])
        walk = dist[:, 0] > 0.1
        hs = types.SimpleNamespace(xy=xy, vel=vel)
        step = H.orca_crowd_step if hc.avoidance == "orca" else H.social_force_step
        nxy, nvel, _ = step(hs, ep, prop, walk, valid, robot, robot, hc, RES, 0.25)
        return (nxy, nvel), nxy

    (_, _), path = jax.lax.scan(step, (jnp.asarray(xy0, jnp.float32), jnp.zeros((N, 2), jnp.float32)), None, steps)
    return np.asarray(path)


def test_two_people_head_on_step_aside_and_pass_without_touching():
    ep, _ = _world()
    # head-on along y = 3.2, a hair apart in y so that the symmetric case is broken
    path = _walk(ep, [[1.0, 3.2], [5.4, 3.21]], [[5.4, 3.2], [1.0, 3.21]], 160)
    gap = np.linalg.norm(path[:, 0] - path[:, 1], axis=1)
    assert gap.min() >= 2 * 0.3 + 0.05 - 1e-6  # bodies never overlap
    lateral = np.abs(path[:, :, 1] - 3.2).max()
    assert lateral > 0.15  # they stepped aside (the forces act before the hard limit does)
    assert path[-1, 0, 0] > 5.0 and path[-1, 1, 0] < 1.4  # and passed each other


def test_a_wall_pushes_a_walker_off_and_nobody_enters_it():
    walls = np.zeros((128, 128), bool)
    walls[:, 64:] = True  # a wall at x >= 3.2 m
    ep, occ = _world(walls, n=1)
    path = _walk(ep, [[2.7, 1.0]], [[2.9, 5.0]], 80)  # aimed close along the wall
    clear = np.asarray(ep.clear_m)
    r = np.clip(np.round(path[:, 0, 1] / RES).astype(int), 0, 127)
    c = np.clip(np.round(path[:, 0, 0] / RES).astype(int), 0, 127)
    assert clear[r, c].min() >= 0.3 - RES  # the body (0.3 m) never reaches into the wall
    # without the wall term (U0 = 0) it would have walked closer
    old = H.SF_U0
    try:
        H.SF_U0 = 0.0
        path0 = _walk(ep, [[2.7, 1.0]], [[2.9, 5.0]], 80)
    finally:
        H.SF_U0 = old
    assert path[:, 0, 0].max() < path0[:, 0, 0].max() - 0.02


def test_a_body_rushing_at_a_wall_stops_or_slides_at_it():
    """6 cm from the wall at full speed toward it and along it: the forces alone would carry the
    body in; the hard limit keeps it out and keeps the part of the step along the wall."""
    walls = np.zeros((128, 128), bool)
    walls[:, 64:] = True  # wall faces at x = 3.175 m
    ep, _ = _world(walls, n=1)
    hc = HumanConfig(avoidance="social_force")
    x0 = 3.175 - 0.3 - 0.06
    step = jax.jit(lambda xy, vel: H.social_force_step(types.SimpleNamespace(xy=xy, vel=vel), ep, xy + jnp.array([[0.0833, 0.0]]), jnp.array([True]),
                                                  jnp.array([True]), jnp.array([-9.0, -9.0]), jnp.array([-9.0, -9.0]),
                                                  hc, RES, 0.25))
    xy, vel, _ = step(jnp.array([[x0, 3.2]]), jnp.array([[1.5, 0.5]]))
    assert float(xy[0, 0]) <= x0 + 0.06  # no further than the wall allows (the body stays out)
    assert float(xy[0, 1]) > 3.2 + 0.01 and float(vel[0, 1]) > 0  # slid along it
    from envs.geometry import disk_clear

    assert bool(disk_clear(ep.clear_m, RES, xy, 0.3)[0])


def test_through_a_door_one_after_the_other_without_overlap():
    walls = np.zeros((128, 128), bool)
    walls[:, 62:66] = True
    walls[54:74, 62:66] = False  # a 1 m door in a wall at x = 3.2 m
    ep, _ = _world(walls, n=2)
    path = _walk(ep, [[1.5, 3.0], [1.5, 3.8]], [[5.0, 3.2], [5.0, 3.4]], 220)
    gap = np.linalg.norm(path[:, 0] - path[:, 1], axis=1)
    assert gap.min() >= 0.65 - 1e-6
    assert np.all(path[-1, :, 0] > 3.6)  # both got through


def test_the_robot_is_an_agent_they_avoid_and_never_walk_into():
    ep, _ = _world(n=1)
    robot = (3.2, 3.22)  # a hair off the line (on it, the forces are symmetric and it waits)
    path = _walk(ep, [[1.0, 3.2]], [[5.4, 3.2]], 160, robot=robot)
    d = np.linalg.norm(path[:, 0] - np.array(robot), axis=1)
    assert d.min() >= 0.3 + 0.25 - 1e-6
    assert np.abs(path[:, 0, 1] - 3.2).max() > 0.3  # walked around it
    assert path[-1, 0, 0] > 5.0


@pytest.mark.parametrize("model", ["social_force", "orca"])
def test_they_keep_out_of_the_robots_whole_capsule_not_only_its_disk(model):
    """The released body (``socialnav_map``: a 1.1 m capsule of radius 0.25 m): a human walking
    along the robot's axis at its front end, and across its side, never comes within 0.3 + 0.25 m
    of the axis (the footprint the collision test uses). Kept out of the centre's disk alone, it
    would stop 0.55 m from the centre: inside the capsule's end."""
    import dataclasses

    from envs.env import SocialNavEnv
    from envs.geometry import axis_offset
    from envs.humans import step_humans
    from tests.test_presets import _walkers, small

    cfg = small("socialnav_map", avoidance=model)
    assert cfg.robot.body_length_m == 1.1 and cfg.robot.radius_m == 0.25
    env = SocialNavEnv(cfg, heights=np.zeros((128, 128), np.float32))
    robot = jnp.array([3.0, 3.21])

    @jax.jit
    def walk(ep, hs, heading):
        def one(hs, k):
            hs = step_humans(k, hs, ep, robot, env.cfg, env.res, env.route_factor, robot_prev_xy=robot,
                             robot_heading=heading)
            return hs, hs.xy[0]
        return jax.lax.scan(one, hs, jax.random.split(jax.random.PRNGKey(0), 60))[1]

    for heading, route in ((0.0, ((5.0, 3.2), (1.0, 3.2))), (0.0, ((3.2, 5.4), (3.2, 1.0))),
                           (math.pi / 2, ((3.0, 5.4), (3.0, 1.0)))):
        ep, hs = _walkers(env, [route], np.nan, speed=0.09)
        xy = walk(ep, hs.replace(vel=jnp.zeros(hs.xy.shape, jnp.float32)), jnp.float32(heading))
        gaps = np.asarray(jnp.linalg.norm(axis_offset(xy, robot, jnp.float32(heading), 0.3), axis=-1))
        assert gaps.min() >= 0.3 + 0.25 - 1e-5, (heading, route, gaps.min())
        assert np.linalg.norm(np.asarray(xy[-1]) - np.asarray(route[0])) > 1.0  # it walked (up to the robot, or round it)


def test_accel_adds_the_drive_the_view_weighted_neighbours_and_the_wall_as_published():
    def accel_in(ep):
        return jax.jit(lambda xy, vel, des, valid: H.social_force_accel(
            xy, vel, des, valid, valid, jnp.array([-50.0, -50.0]), jnp.zeros(2), ep.clear_m, RES, 0.06))

    open_ep, _ = _world(n=3)
    accel = accel_in(open_ep)
    far = [9.0, 9.0]
    # the drive alone: (desired - v) / tau, a human more than the clearance cap (1.2 m) from walls
    a = np.asarray(accel(jnp.array([[3.2, 3.2], far, far]), jnp.array([[0.5, 0.0], [0, 0], [0, 0]]),
                         jnp.array([[1.3, 0.2], [0, 0], [0, 0]]), jnp.array([True, False, False])))
    np.testing.assert_allclose(a[0], [(1.3 - 0.5) / 0.5, 0.2 / 0.5], rtol=1e-5)
    # a standing neighbour 1 m ahead pushes twice as hard as the same neighbour 1 m behind (c = 0.5)
    walking = jnp.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    one = jnp.array([True, True, False])
    ahead = np.asarray(accel(jnp.array([[2.7, 3.2], [3.7, 3.2], far]), walking, walking, one))[0]
    behind = np.asarray(accel(jnp.array([[3.7, 3.2], [2.7, 3.2], far]), walking, walking, one))[0]
    want = ref_pair_force(np.array([-1.0, 0.0]), 0.0, np.array([1.0, 0.0]))
    np.testing.assert_allclose(ahead, want, rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(behind, -0.5 * want, rtol=2e-3, atol=1e-6)
    # the wall: 0.5 m from the wall cells' centres, 0.475 m from their faces: U0 / R exp(-d / R), away
    walls = np.zeros((128, 128), bool)
    walls[:, 64:] = True  # wall cells from x = 3.2 m
    wall_ep, _ = _world(walls, n=3)
    a = np.asarray(accel_in(wall_ep)(jnp.array([[2.7, 3.2], far, far]), jnp.zeros((3, 2)), jnp.zeros((3, 2)),
                                     jnp.array([True, False, False])))
    np.testing.assert_allclose(a[0], [-10.0 / 0.2 * math.exp(-0.475 / 0.2), 0.0], rtol=1e-5, atol=1e-6)


def _crowd_run(model, slots, devices=None):
    """A* on 6 crowded episodes of the default preset's kinematics on a small scene under ``model``."""
    import dataclasses

    from envs.baselines.astar import astar
    from envs.env import SocialNavEnv
    from envs.rollout import run_episodes
    from tests.test_presets import small

    cfg = small("socialnav_map", max_humans=4, min_humans=3, area_per_human_m2=6.0, avoidance=model)
    env = SocialNavEnv(dataclasses.replace(cfg, max_steps=80))
    pol = astar(env.res, env.cfg.robot.radius_m, env.cfg.success_m, env.cfg.robot.turn_deg)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(11), i))(np.arange(6))
    return cfg, env, run_episodes(env, pol, keys, slots=slots, devices=devices, record=True)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["social_force", "orca"])
def test_episodes_under_reacting_crowds_do_not_depend_on_the_layout(model):
    """One slot on one device gives the same bits as two slots on each of two devices (a second
    pool program per model: in the slow step; the walkers' layouts are tested in the main one)."""
    out = _crowd_run(model, 3)[2]
    one = _crowd_run(model, 1, devices=1)[2]
    for k in ("robot", "humans", "steps", "min_human_m", "psc_steps", "collided"):
        np.testing.assert_array_equal(one[k], out[k], err_msg=k)


@pytest.mark.parametrize("model", ["social_force", "orca"])
def test_episodes_under_social_force_keep_bodies_apart_and_out_of_walls(model):
    """Whole episodes (A*, the default preset's kinematics on a small scene, crowded): at every
    recorded step no two present humans closer than 2 r + 5 cm and no human body in a wall; the
    humans do move."""
    from envs.geometry import disk_clear

    cfg, env, out = _crowd_run(model, 3)
    hum, present, valid = out["humans"][..., :2], out["present"], out["human_valid"]
    moved = 0.0
    for e in range(len(out["steps"])):
        T = int(out["steps"][e]) + 1
        on = present[e, :T] & valid[e][None]
        xy = hum[e, :T]
        d = np.linalg.norm(xy[:, :, None] - xy[:, None, :], axis=-1)
        pair = on[:, :, None] & on[:, None, :] & ~np.eye(xy.shape[1], dtype=bool)[None]
        # (a start inside another's reach is the sampler's: check from the first step on)
        assert np.all(d[1:][pair[1:]] >= 2 * cfg.humans.radius_m + 0.05 - 1e-5), e
        clear = clearance(jnp.asarray(out["occupancy"][e]), env.res)
        ok = np.asarray(disk_clear(clear, env.res, jnp.asarray(xy[on]), cfg.humans.radius_m))
        assert ok.all(), e
        moved += np.abs(np.diff(xy, axis=0))[on[1:]].sum()
    assert moved > 1.0


def test_disturbance_is_zero_where_no_human_met_the_robot_and_measured_where_one_did():
    """Humans that wait for a robot close ahead (``react_to_robot``), a robot turning in place at
    its start: the robot-free copy of each episode (the same keys, the robot unseen) matches the
    real one exactly in every episode where no human came within 1 m of the robot, so the
    deviation there is exactly 0; where one waited for it, the deviation is positive. Humans that
    ignore the robot read 0 by construction."""
    import dataclasses

    from envs.env import SocialNavEnv
    from envs.policy import Policy, static_fn
    from envs.rollout import run_episodes
    from sncore.actions import LEFT
    from tests.test_presets import small

    turn = Policy(static_fn(lambda p, o, s: jnp.int32(0), "turn"), static_fn(lambda p, ps, o, s: (ps, jnp.int32(LEFT)), "turn"),
                  reads_depth=False)
    cfg = small("socialnav_map_blocking", max_humans=4, min_humans=4, area_per_human_m2=6.0, react_to_robot=True,
                on_path_prob=1.0)
    env = SocialNavEnv(dataclasses.replace(cfg, max_steps=120))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(2), i))(np.arange(12))
    out = run_episodes(env, turn, keys, slots=4)
    dev, extra, near = out["human_deviation_m"], out["human_extra_path_m"], out["min_human_m"]
    far = near > 1.0 + 0.1  # no human within the 1 m it waits at (0.1 m: a human's step, sub-stepped)
    assert far.any() and (~far).any()
    assert np.all(dev[far] == 0.0) and np.all(extra[far] == 0.0)
    assert dev.max() > 0.0 and np.all(dev >= 0.0)
    np.testing.assert_array_equal(out["metrics"]["H_dev_m"], dev)
    # humans that ignore the robot keep no robot-free copy (traced shapes: no program compiled),
    # and a state without one reads 0 in the pool's results
    from envs.rollout import _result, reset_shape

    blind = SocialNavEnv(dataclasses.replace(env.cfg, humans=dataclasses.replace(cfg.humans, react_to_robot=False)))
    proto = reset_shape(blind, keys[0]).pipeline_state
    assert not blind.disturbs and proto.dev_sum is None and proto.ghost is None and proto.extra_path is None
    assert reset_shape(env, keys[0]).pipeline_state.dev_sum is not None
    res = _result(blind, jax.tree_util.tree_map(lambda x: jnp.ones(x.shape, x.dtype), proto), jnp.int32(0), None)
    assert float(res["human_deviation_m"]) == 0.0 and float(res["human_extra_path_m"]) == 0.0


def test_orca_crowd_velocities_equal_the_numpy_rvo2_port_per_human():
    """Each human's ORCA velocity: RVO2's lines against the other humans and the robot (half the
    avoidance each, combined radii, the neighbour distance) and its linear program, as the NumPy
    port of RVO2 in tests/test_orca.py computes them one agent at a time."""
    from tests.test_orca import np_lines, np_solve

    hc = HumanConfig(avoidance="orca")
    rng = np.random.default_rng(4)
    fn = jax.jit(lambda *a: H.orca_crowd_velocity(*a, hc, 0.25, 32.0))
    for _ in range(6):
        N = 4
        xy = rng.uniform(0, 4, (N, 2))
        vel = rng.normal(size=(N, 2)) * 0.05
        pref = rng.normal(size=(N, 2)) * 0.06
        speed = rng.uniform(0.06, 0.1, N)
        valid = np.array([True, True, True, rng.random() < 0.5])
        robot, rstep = rng.uniform(0, 4, 2), rng.normal(size=2) * 0.1
        got = np.asarray(fn(jnp.asarray(xy, jnp.float32), jnp.asarray(vel, jnp.float32), jnp.asarray(pref, jnp.float32),
                            jnp.asarray(speed, jnp.float32), jnp.asarray(valid), jnp.asarray(robot, jnp.float32),
                            jnp.asarray(rstep, jnp.float32)))
        for i in range(N):
            if not valid[i]:
                assert np.all(got[i] == 0)
                continue
            lines = []
            for j in range(N + 1):
                if j == i or (j < N and not valid[j]):
                    continue
                op, ov = (xy[j], vel[j]) if j < N else (robot, rstep)
                if np.linalg.norm(op - xy[i]) > H.ORCA_NEIGHBOR_M:
                    continue
                r = 2 * 0.3 + 0.05 if j < N else 0.3 + 0.25 + 0.05
                lines += np_lines(xy[i], vel[i], [(op, ov)], r, 32.0, 0.5)
            want = np_solve(lines, speed[i], pref[i])
            np.testing.assert_allclose(got[i], want, atol=2e-5)


def test_orca_humans_head_on_pass_without_touching():
    ep, _ = _world()
    hc = HumanConfig(avoidance="orca")
    path = _walk(ep, [[1.0, 3.2], [5.4, 3.21]], [[5.4, 3.2], [1.0, 3.21]], 160, hc=hc)
    gap = np.linalg.norm(path[:, 0] - path[:, 1], axis=1)
    assert gap.min() >= 2 * 0.3 + 0.05 - 1e-6
    assert np.abs(path[:, :, 1] - 3.2).max() > 0.15
    assert path[-1, 0, 0] > 5.0 and path[-1, 1, 0] < 1.4
