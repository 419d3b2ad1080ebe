"""Branches of the policy, the planner and the simulator that a wrong implementation would break:
hand-built cases with known answers and independent references (scikit-image)."""

import functools
import math

import numpy as np
import pytest

import jax
import jax.numpy as jnp
from skimage.morphology import dilation, disk

from envs.config import CameraConfig, EnvConfig, HumanConfig, SceneConfig
from envs.env import FORWARD, LEFT, RIGHT, SocialNavEnv
from envs.raycast import render_depth
from sncore import coords, planner, projection
from sncore import policy as snm
from sncore import variants
from sncore.config import PolicyConfig
from tests.programs import jitted

CAM = CameraConfig(width=24, height=18)
PCFG = PolicyConfig.for_camera(CAM, map_cells=256, window_cells=64, max_humans=3)


@pytest.mark.parametrize("r", [0, 1, 2, 3, 4.5, 6])
def test_dilate_equals_skimage_disk(r):
    rng = np.random.default_rng(int(r * 10))
    m = rng.random((40, 50)) > 0.97
    got = np.asarray(planner.dilate(jnp.asarray(m), jnp.float32(r), 6))
    # skimage's disk(k) holds the offsets with dy^2 + dx^2 <= k^2 (integer k); ours takes <= r^2
    want = dilation(m, disk(int(math.floor(r)))).astype(bool) if r >= 1 else m
    if r != int(r):  # 4.5: the offsets with d^2 <= 20.25, i.e. disk(4) plus (dy, dx) with d^2 in (16, 20.25]
        fp = np.zeros((13, 13), bool)
        yy, xx = np.mgrid[-6:7, -6:7]
        fp[yy ** 2 + xx ** 2 <= r * r] = True
        want = dilation(m, fp).astype(bool)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("deg,want", [(14.9, FORWARD), (-14.9, FORWARD), (15.2, LEFT), (-15.2, RIGHT),
                                      (170.0, LEFT), (-170.0, RIGHT)])
def test_choose_action_turns_at_the_15_degree_boundary(deg, want):
    a = jnp.array([10.0, 10.0])
    heading = 0.4
    tgt = a + 5.0 * jnp.array([math.cos(heading + math.radians(deg)), math.sin(heading + math.radians(deg))])
    assert int(planner.choose_action(a, heading, tgt, jnp.bool_(False), jnp.bool_(True))) == want
    assert int(planner.choose_action(a, heading, tgt, jnp.bool_(True), jnp.bool_(True))) == 0  # at the goal: stop
    assert int(planner.choose_action(a, heading, tgt, jnp.bool_(False), jnp.bool_(False))) == 0  # no path: stop


def test_window_origin_is_clipped_at_the_map_edge():
    M, W = PCFG.map_cells, PCFG.window_cells
    for cell, want in [((128.0, 128.0), (96, 96)), ((3.0, 250.0), (M - W, 0)), ((255.0, 0.0), (0, M - W))]:
        r, c = coords.window_origin(jnp.asarray(cell), PCFG)
        assert (int(r), int(c)) == want


def test_leak_through_a_thin_wall_is_not_a_short_term_goal():
    # field values that drop across a one-cell wall far more than the distance (a leak)
    field = np.full((20, 20), 50.0, np.float32)
    agent = (10, 10)
    field[10, 15] = 10.0  # 5 cells away, 40 lower: a leak
    field[10, 6] = 45.0  # 4 cells away, 5 lower: genuine
    stg, ok = planner.short_term_goal(jnp.asarray(field), jnp.array([10.0, 10.0]), 4.0, 5.0)
    assert bool(ok) and tuple(np.asarray(stg).astype(int)) == (6, 10)
    del agent


def test_goal_inside_obstacles_snaps_to_the_nearest_traversable_cells():
    obst = np.zeros((40, 40), bool)
    obst[15:25, 15:25] = True  # the goal (20, 20) sits inside an obstacle block
    free, src = planner.traversable(jnp.asarray(obst), jnp.array([5.0, 5.0]), jnp.array([20.0, 20.0]),
                                    jnp.float32(2.0), jnp.float32(2.0), 6)
    free, src = np.asarray(free), np.asarray(src)
    assert src.any() and not (src & ~free).any()
    yy, xx = np.nonzero(src)
    d = np.hypot(xx - 20, yy - 20)
    nearest = np.hypot(*np.nonzero(free)[::-1] - np.array([[20], [20]])).min()
    assert d.min() == pytest.approx(nearest) and d.max() <= nearest + 2.0 + 1e-6


def test_snap_to_reachable_picks_reachable_cells_nearest_the_goal():
    free = np.ones((30, 30), bool)
    free[:, 15] = False  # a wall with no door: the goal side is cut off
    src = np.asarray(planner.snap_to_reachable(jnp.asarray(free), jnp.array([5.0, 5.0]), jnp.array([25.0, 12.0]),
                                               jnp.float32(1.0), jnp.bool_(True)))
    yy, xx = np.nonzero(src)
    assert len(xx) and xx.max() < 15  # all on the agent's side
    assert xx.min() >= 13  # against the wall, nearest the goal
    assert np.all(np.hypot(xx - 25, yy - 12) <= 11.0 + 1.0 + 1e-6)


def test_mark_collision_marks_cells_ahead_with_the_stuck_width():
    M = PCFG.map_cells
    marks = jnp.zeros((M, M), bool)
    agent = jnp.array([100.0, 120.0])
    m1 = np.asarray(snm.mark_collision(marks, agent, 0.0, 1, PCFG))
    rows, cols = np.nonzero(m1)
    assert set(cols) == {104, 105} and set(rows) == {119, 120, 121}  # 0.20-0.25 m ahead, 3 wide
    m4 = np.asarray(snm.mark_collision(marks, agent, math.pi / 2, 4, PCFG))
    rows, cols = np.nonzero(m4)
    assert set(rows) == {124, 125} and set(cols) == set(range(96, 105))  # facing +y: ahead in rows, 9 wide


def _obs(pose, goal, depth, blocked=False):
    return {"pose": jnp.asarray(pose, jnp.float32), "goal": jnp.asarray(goal, jnp.float32), "depth": depth,
            "humans_xy": jnp.zeros((3, 2)), "humans_heading": jnp.zeros(3),
            "humans_valid": jnp.zeros(3, bool), "blocked": jnp.bool_(blocked)}


def _depth(hm, pose, xy=None, valid=None):
    xy = jnp.zeros((1, 2)) if xy is None else jnp.asarray(xy, jnp.float32)
    valid = jnp.zeros(len(xy), bool) if valid is None else jnp.asarray(valid)
    return render_depth(CAM, jnp.asarray(hm), 0.05, jnp.asarray(pose, jnp.float32), xy, valid, 0.3, 1.7)


def test_a_human_seen_then_gone_is_cleared_but_a_wall_stays():
    hm = np.zeros((200, 200), np.float32)
    hm[20:180, 140] = 2.5  # a wall 4 m ahead of (3, 5)
    pose = jnp.array([3.0, 5.0, 0.0])
    M = PCFG.map_cells
    st = jnp.zeros((M, M), bool)
    half = M // 2
    with_h = np.asarray(projection.update_static_map(st, _depth(hm, pose, [[5.0, 5.0]], [True]), pose, pose, PCFG))
    # the human's front surface (x 4.7 m, 1.7 m away: beyond the floor the camera cannot see)
    human = with_h[half - 3:half + 4, half + 34 - 2:half + 34 + 3]
    wall_side = with_h[half + 20:half + 30, half + 78:half + 82]  # the wall beside the human, y 6-6.5 m
    assert human.any() and wall_side.any()
    gone = np.asarray(projection.update_static_map(jnp.asarray(with_h), _depth(hm, pose), pose, pose, PCFG))
    assert not gone[half - 3:half + 4, half + 34 - 2:half + 34 + 3].any()  # seen as floor now: cleared
    np.testing.assert_array_equal(gone[half + 20:half + 30, half + 78:half + 82] & wall_side, wall_side)  # wall stays
    assert gone[half - 3:half + 4, half + 78:half + 82].any()  # the wall behind where the human stood: seen now


def test_no_path_recovery_turns_drops_marks_then_stops():
    cfg = snm.make_config(PCFG)
    hm = np.zeros((200, 200), np.float32)
    pose = [5.0, 5.0, 0.0]
    obs = _obs(pose, [8.0, 5.0], _depth(hm, pose))
    st = snm.init(cfg, obs)
    M = PCFG.map_cells
    yy, xx = np.mgrid[:M, :M]
    ring = np.abs(np.hypot(yy - M // 2, xx - M // 2) - 6) < 1.0  # a closed ring 0.3 m around the robot
    marks = np.zeros((M, M), bool)
    marks[M // 2 + 30, M // 2 + 30] = True
    st = st.replace(static_map=jnp.asarray(ring), marks=jnp.asarray(marks))
    act = jax.jit(snm.act)
    acts, losts = [], []
    for _ in range(cfg.shapes.give_up_steps + 2):
        st, a, info = act(cfg, st, obs)
        acts.append(int(a))
        losts.append(int(st.lost))
        assert not bool(info["has_path"])
        assert not np.asarray(st.marks).any()  # collision marks dropped
    n = cfg.shapes.give_up_steps
    assert acts[:n] == [LEFT] * n  # turning to look
    assert acts[n] == 0  # then it gives up
    assert losts[:3] == [1, 2, 3]


def test_near_the_goal_it_aims_at_the_goal_itself():
    # the goal 0.45 m straight ahead behind a short wall stub: the planner's short-term goal lies
    # round the stub (a turn), but within 2 ring radii (0.5 m) the goal itself is the target
    cfg = snm.make_config(PCFG)
    hm = np.zeros((200, 200), np.float32)
    pose = [5.0, 5.0, 0.0]
    M = PCFG.map_cells
    stub = np.zeros((M, M), bool)
    stub[M // 2 - 4:M // 2 + 5, M // 2 + 5] = True
    act = jax.jit(snm.act)
    obs = _obs(pose, [5.45, 5.0], _depth(hm, pose))
    st, a, info = act(cfg, snm.init(cfg, obs).replace(static_map=jnp.asarray(stub)), obs)
    stg = np.asarray(info["stg"]) - PCFG.window_cells // 2  # relative to the agent, at the window's centre
    assert abs(math.degrees(math.atan2(stg[1], stg[0]))) > 15  # the ring's best cell is round the stub
    assert int(a) == FORWARD  # but it heads for the goal
    obs = _obs(pose, [5.65, 5.0], _depth(hm, pose))  # 0.65 m: beyond the override, the planner leads
    _, a2, _ = act(cfg, snm.init(cfg, obs).replace(static_map=jnp.asarray(stub)), obs)
    assert int(a2) in (LEFT, RIGHT)


SMALL = EnvConfig(scene=SceneConfig(size_m=6.4, geodesic_min_m=1.5, geodesic_max_m=6.0, furniture=0),
                  camera=CameraConfig(width=16, height=12),
                  humans=HumanConfig(fixed_count=0, min_humans=0, max_humans=1), max_steps=7)


@pytest.fixture(scope="module")
def wall_env():
    hm = np.zeros((128, 128), np.float32)
    hm[:, 80] = 2.5  # a wall at x = 4.0 m
    return SocialNavEnv(SMALL, heights=hm)


@functools.lru_cache(maxsize=None)
def _jitted(env):
    """(reset, observe, step) of ``env``, compiled once for all the tests that use it."""
    return jitted(env, "reset"), jitted(env, "observe"), jitted(env, "step")


def _at(env, pose):
    reset, observe, _ = _jitted(env)
    s = reset(jax.random.PRNGKey(0))
    sim = s.pipeline_state.replace(pose=jnp.asarray(pose, jnp.float32))
    return s.replace(pipeline_state=sim, obs=observe(sim))


def test_forward_into_a_wall_slides_along_it_and_counts_bumps(wall_env):
    env = wall_env
    step = _jitted(env)[2]
    f = env.cfg.robot.forward_m
    # 45 deg into the wall, close to it: the x part is blocked, the step slides along y
    s = _at(env, [4.0 - 0.025 - 0.25 - 0.08, 3.0, math.pi / 4])
    s2 = step(s, FORWARD)
    p0, p1 = np.asarray(s.pipeline_state.pose), np.asarray(s2.pipeline_state.pose)
    assert p1[0] == pytest.approx(p0[0]) and p1[1] - p0[1] == pytest.approx(f * math.sin(math.pi / 4), abs=1e-5)
    moved = np.linalg.norm(p1[:2] - p0[:2])
    assert float(s2.pipeline_state.path_m) == pytest.approx(moved, abs=1e-5)  # path length = distance moved
    assert moved > 0.6 * f and not bool(s2.pipeline_state.blocked)  # 0.147 m of a 0.208 m step: not blocked
    assert int(s2.pipeline_state.bumps) == 0
    # straight at the wall: no move at all, blocked, another bump
    s = _at(env, [4.0 - 0.025 - 0.25 - 0.05, 3.0, 0.0])
    s3 = step(s, FORWARD)
    assert np.allclose(np.asarray(s3.pipeline_state.pose), np.asarray(s.pipeline_state.pose))
    assert bool(s3.pipeline_state.blocked) and float(s3.pipeline_state.path_m) == 0.0
    assert int(s3.pipeline_state.bumps) == 1
    # the step limit ends the episode
    s = _at(env, [1.0, 3.0, math.pi / 2])
    for _ in range(env.cfg.max_steps):
        s = step(s, LEFT)
    assert bool(s.pipeline_state.done) and int(s.pipeline_state.t) == env.cfg.max_steps
    s4 = step(s, FORWARD)  # finished: frozen
    assert np.allclose(np.asarray(s4.pipeline_state.pose), np.asarray(s.pipeline_state.pose))


def test_turning_never_blocks_and_right_turns_clockwise(wall_env):
    env = wall_env
    s = _at(env, [2.0, 3.0, 0.0])
    s2 = _jitted(env)[2](s, RIGHT)
    assert not bool(s2.pipeline_state.blocked)
    assert float(s2.pipeline_state.pose[2]) == pytest.approx(-math.radians(env.cfg.robot.turn_deg), abs=1e-6)


def test_no_dithering_a_turn_right_after_the_opposite_turn_keeps_turning_the_same_way():
    """Goal 60 degrees to the right: a fresh policy turns right; one that just turned left keeps
    turning left (the short-term goal flips between near-equal cells), and forward is unaffected."""
    cfg = snm.make_config(PCFG)
    hm = np.zeros((200, 200), np.float32)
    pose = [5.0, 5.0, 0.0]
    goal = [5.0 + 2.0 * math.cos(-1.05), 5.0 + 2.0 * math.sin(-1.05)]
    obs = _obs(pose, goal, _depth(hm, pose))
    act = jax.jit(snm.act)
    st = snm.init(cfg, obs)
    assert int(act(cfg, st, obs)[1]) == planner.RIGHT
    assert int(act(cfg, st.replace(last=jnp.int32(planner.LEFT)), obs)[1]) == planner.LEFT
    assert int(act(cfg, st.replace(last=jnp.int32(planner.RIGHT)), obs)[1]) == planner.RIGHT
    # the rule off (``turn_lock`` False, the released code's turns): it turns right at once
    free = variants.config(PCFG, "socialnav_map/no_turn_lock")
    assert int(act(free, st.replace(last=jnp.int32(planner.LEFT)), obs)[1]) == planner.RIGHT
    ahead = _obs(pose, [7.0, 5.0], _depth(hm, pose))
    assert int(act(cfg, snm.init(cfg, ahead).replace(last=jnp.int32(planner.LEFT)), ahead)[1]) == planner.FORWARD
