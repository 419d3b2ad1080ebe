"""SocialNav-Map+'s next-step safety layer (``sncore.safety``) on hand-built cases with known
answers: the constant-velocity estimate, each candidate's clearance against closed-form
distances, the static check of the forward step, and which action the layer takes."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sncore import safety
from sncore.actions import FORWARD, LEFT, RIGHT, STOP


def test_constant_velocity_is_the_last_displacement_and_zero_without_two_observations():
    hist = jnp.array([[[0.0, 0.0], [1.0, 0.0], [1.1, -0.2]],
                      [[5.0, 5.0], [9.0, 9.0], [2.0, 3.0]],
                      [[0.0, 0.0], [1.0, 1.0], [4.0, 4.0]]])  # newest unseen (a stale position stored)
    valid = jnp.array([[True, True, True], [True, False, True], [True, True, False]])
    v = np.asarray(safety.constant_velocity(hist, valid))
    np.testing.assert_allclose(v, [[0.1, -0.2], [0.0, 0.0], [0.0, 0.0]], atol=1e-6)
    # over two steps: the first human from its oldest point; the unseen newest still gives 0
    v2 = np.asarray(safety.constant_velocity(hist, valid, 2))
    np.testing.assert_allclose(v2, [[0.55, -0.1], [-1.5, -1.0], [0.0, 0.0]], atol=1e-6)


def test_the_layers_velocity_is_the_mean_over_its_window_and_falls_back_to_one_step():
    t = np.arange(6, dtype=np.float32)
    walker = np.stack([0.1 * t, -0.05 * t], -1)  # constant velocity (0.1, -0.05) m/step
    rocker = np.stack([np.zeros(6), 0.07 * (t % 2)], -1)  # back and forth 0.07 m each step
    late = np.stack([0.2 * t, np.zeros(6)], -1)  # seen for the last two steps only
    hist = jnp.asarray(np.stack([walker, rocker, late]), jnp.float32)
    valid = jnp.array([[True] * 6, [True] * 6, [False] * 4 + [True] * 2])
    for w in (1, 2, 4, 5):
        v = np.asarray(safety.constant_velocity(hist, valid, w))
        np.testing.assert_allclose(v[0], [0.1, -0.05], atol=1e-6)  # any window
        np.testing.assert_allclose(v[2], [0.2, 0.0], atol=1e-6)  # too short for the window: one step
    # the rocker: its last step over one step (t 4 -> 5: +0.07), nothing over an even window
    np.testing.assert_allclose(np.asarray(safety.constant_velocity(hist, valid, 1))[1], [0.0, 0.07], atol=1e-6)
    np.testing.assert_allclose(np.asarray(safety.constant_velocity(hist, valid, 4))[1], [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(safety.constant_velocity(hist, valid, 5))[1], [0.0, 0.07 / 5], atol=1e-6)
    # a window longer than the history is clipped to it (n - 1 = 5 steps)
    np.testing.assert_allclose(np.asarray(safety.constant_velocity(hist, valid, 50)),
                               np.asarray(safety.constant_velocity(hist, valid, 5)), atol=1e-7)


def test_walking_humans_are_the_valid_ones_at_or_above_the_speed():
    v = jnp.array([[0.02, 0.0], [0.0, -0.0199], [0.012, 0.016], [0.5, 0.5], [0.0, 0.0]])
    valid = jnp.array([True, True, True, False, True])
    got = np.asarray(safety.walking(valid, v, 0.02))
    np.testing.assert_array_equal(got, [True, False, True, False, False])  # |(0.012, 0.016)| = 0.02
    np.testing.assert_array_equal(np.asarray(safety.walking(valid, v, 0.0)), [True, True, True, False, True])


def test_clearances_against_closed_form_distances():
    # robot at the origin facing +y, forward step 0.2 m; a human at (1, 0) walking -x at 0.1 m/step
    pose = jnp.array([0.0, 0.0, math.pi / 2])
    xy, v = jnp.array([[1.0, 0.0], [50.0, 50.0]]), jnp.array([[-0.1, 0.0], [0.0, 0.0]])
    valid = jnp.array([True, False])  # the far one is not observed: never counts
    for steps in (1.0, 3.0, 10.0):
        got = np.asarray(safety.clearances(pose, 0.2, xy, v, valid, steps, 10))
        ks = np.arange(1, int(steps) + 1)
        human = np.stack([1.0 - 0.1 * ks, np.zeros_like(ks, float)], -1)
        want_fwd = np.linalg.norm(human - [0.0, 0.2], axis=-1).min()
        want_stay = np.linalg.norm(human, axis=-1).min()
        np.testing.assert_allclose(got, [want_fwd, want_stay, want_stay], rtol=1e-5)
    # k stops at the horizon even when more steps are asked for: a human 2 m away walking at the
    # robot comes within 1 m at k = 10, 0.9 m at k = 11
    far = jnp.array([[2.0, 0.0], [50.0, 50.0]])
    for steps in (10.0, 25.0):
        np.testing.assert_allclose(np.asarray(safety.clearances(pose, 0.2, far, v, valid, steps, 10))[1:], [1.0, 1.0],
                                   rtol=1e-5)
    # a heading off the axes and a human beside the forward step (no mirror symmetry)
    pose2 = jnp.array([0.3, -0.2, 0.7])
    xy2, v2 = jnp.array([[0.8, 0.5], [50.0, 50.0]]), jnp.array([[0.0, -0.05], [0.0, 0.0]])
    got = np.asarray(safety.clearances(pose2, 0.25, xy2, v2, valid, 4.0, 10))
    ks = np.arange(1, 5)[:, None]
    human = np.array([0.8, 0.5]) + ks * np.array([0.0, -0.05])
    ahead = np.array([0.3, -0.2]) + 0.25 * np.array([math.cos(0.7), math.sin(0.7)])
    np.testing.assert_allclose(got, [np.linalg.norm(human - ahead, axis=-1).min(),
                                     np.linalg.norm(human - [0.3, -0.2], axis=-1).min(),
                                     np.linalg.norm(human - [0.3, -0.2], axis=-1).min()], rtol=1e-5)
    # no human counts: infinite clearance; 0 steps ahead: nothing counts either
    assert np.all(np.isinf(safety.clearances(pose, 0.2, xy, v, jnp.array([False, False]), 3.0, 10)))
    assert np.all(np.isinf(safety.clearances(pose, 0.2, xy, v, valid, 0.0, 10)))


def test_static_clear_sees_an_obstacle_within_the_radius_only():
    occ = np.zeros((20, 20), bool)
    occ[10, 14] = True  # row 10, col 14
    f = jax.jit(lambda cell, r: safety.static_clear(jnp.asarray(occ), cell, r, 6))
    assert not bool(f(jnp.array([11.0, 10.0]), 3.0))  # 3 cells away: within 3
    assert bool(f(jnp.array([10.0, 10.0]), 3.0))  # 4 cells away
    assert not bool(f(jnp.array([10.0, 10.0]), 4.0))
    assert bool(f(jnp.array([5.0, 5.0]), 0.0))
    assert not bool(f(jnp.array([14.0, 10.0]), 0.0))  # on the obstacle
    assert not bool(f(jnp.array([-1.0, 5.0]), 1.0)) and not bool(f(jnp.array([5.0, 25.0]), 1.0))  # off the grid
    # near the edge the grid's outside counts as blocked
    assert not bool(f(jnp.array([1.0, 10.0]), 2.0)) and bool(f(jnp.array([2.0, 10.0]), 2.0))
    # radius 0 (the cell alone) on a 12 x 16 grid: each edge cell reads itself, not its neighbour
    # inwards (an obstacle there), and the cells one past each edge are outside
    occ2 = np.zeros((12, 16), bool)
    occ2[1, 5] = occ2[10, 5] = occ2[6, 1] = occ2[6, 14] = True
    f2 = jax.jit(lambda cell: safety.static_clear(jnp.asarray(occ2), cell, 0.0, 6))
    for col, row in [(5, 0), (5, 11), (0, 6), (15, 6)]:
        assert bool(f2(jnp.array([col, row], jnp.float32))), (col, row)
    for col, row in [(-1, 6), (16, 6), (5, -1), (5, 12)]:
        assert not bool(f2(jnp.array([col, row], jnp.float32))), (col, row)


@pytest.mark.parametrize("action,clear,fwd_ok,enabled,want", [
    (LEFT, [0.9, 0.3, 0.3], True, True, FORWARD),   # turning in a human's path: step out of it
    (LEFT, [0.9, 0.3, 0.3], False, True, LEFT),     # ... unless a wall is ahead
    (LEFT, [0.9, 0.3, 0.3], True, False, LEFT),     # the layer off
    (LEFT, [0.5, 0.7, 0.7], True, True, LEFT),      # already safe enough (0.7 >= 0.6)
    (LEFT, [0.9, 0.6, 0.6], True, True, LEFT),      # exactly at safe_m counts as safe
    (FORWARD, [0.2, 0.5, 0.5], True, True, LEFT),   # walking into one: stay (turn) instead
    (FORWARD, [0.2, 0.1, 0.1], True, True, FORWARD),  # every other choice is worse: the planner's
    (RIGHT, [0.3, 0.3, 0.3], True, True, RIGHT),    # a tie: the planner's
    (STOP, [0.9, 0.1, 0.1], True, True, STOP),      # stop is kept
    (FORWARD, [0.9, 0.3, 0.3], False, True, FORWARD),  # no human near: a wall ahead is the planner's business
    (FORWARD, [0.3, 0.5, 0.5], False, True, LEFT),  # a human near and a wall ahead: stay
    (LEFT, [0.2, 0.3, 0.9], True, True, RIGHT),     # each turn judged by its own clearance
    (RIGHT, [0.9, 0.8, 0.3], True, True, FORWARD),
    (FORWARD, [0.2, 0.3, 0.9], False, True, RIGHT),  # a wall ahead rules out forward only
])
def test_safe_action_picks_the_most_clearance_only_when_the_planner_is_unsafe(action, clear, fwd_ok, enabled, want):
    got, took = safety.safe_action(jnp.int32(action), jnp.array(clear, jnp.float32), jnp.bool_(fwd_ok), 0.6,
                                   jnp.bool_(enabled))
    assert int(got) == want and bool(took) == (want != action)


@pytest.mark.parametrize("turn", [LEFT, RIGHT])
def test_a_wait_takes_the_given_turn_where_both_turns_tie(turn):
    """Staying in place, both turns have the same clearance: the layer takes ``turn`` (the turn
    toward the planner's target under ``safe_turn_toward``); where they differ, the better one."""
    f = jax.jit(safety.safe_action)
    got, took = f(jnp.int32(FORWARD), jnp.array([0.2, 0.5, 0.5]), jnp.bool_(True), 0.6, jnp.bool_(True), jnp.int32(turn))
    assert int(got) == turn and bool(took)
    got, _ = f(jnp.int32(FORWARD), jnp.array([0.2, 0.5, 0.4]), jnp.bool_(True), 0.6, jnp.bool_(True), jnp.int32(RIGHT))
    assert int(got) == LEFT
    got, _ = f(jnp.int32(LEFT), jnp.array([0.9, 0.3, 0.3]), jnp.bool_(True), 0.6, jnp.bool_(True), jnp.int32(RIGHT))
    assert int(got) == FORWARD  # forward best: the turn does not matter
    got, took = f(jnp.int32(FORWARD), jnp.array([0.9, 0.5, 0.5]), jnp.bool_(True), 0.6, jnp.bool_(True), jnp.int32(RIGHT))
    assert int(got) == FORWARD and not bool(took)  # safe: the planner's


def test_turn_side_is_the_sign_of_the_bearing_to_the_target():
    from sncore import planner

    rng = np.random.default_rng(4)
    agent = rng.uniform(0, 50, (200, 2)).astype(np.float32)
    target = rng.uniform(0, 50, (200, 2)).astype(np.float32)
    heading = rng.uniform(-4, 4, 200).astype(np.float32)
    got = np.asarray(jax.jit(jax.vmap(planner.turn_side))(agent, heading, target))
    bearing = np.arctan2(target[:, 1] - agent[:, 1], target[:, 0] - agent[:, 0])
    left = np.sin(bearing - heading) > 0  # the target lies counter-clockwise of the heading
    keep = np.abs(np.sin(bearing - heading)) > 1e-4
    np.testing.assert_array_equal(got[keep], np.where(left, LEFT, RIGHT)[keep])


def _plus_step(hyper, wall_ahead, ys=(6.1, 6.0)):
    """Policy steps of SocialNav-Map(+) at pose (5, 5, 0) with its goal behind it (the planner
    turns in place) and a human to its left at (5, y) for y in ``ys`` (by default 1.1 then 1.0 m
    away, walking at it at 0.1 m per step). Returns the last step's action, whether the layer
    acted, and the action the state keeps as its last."""
    from envs.config import CameraConfig
    from sncore import policy as snm
    from sncore.config import PolicyConfig
    from tests.test_policy import depth_of

    cam = CameraConfig(width=24, height=18)
    pcfg = PolicyConfig.for_camera(cam, map_cells=256, window_cells=64, max_humans=3)
    hm = np.zeros((400, 400), np.float32)
    if wall_ahead:
        hm[95:106, 106:110] = 2.5  # cells x in [5.3, 5.5) m, y in [4.75, 5.3): 0.3 m ahead
    pose = jnp.array([5.0, 5.0, 0.0])
    cfg = snm.make_config(pcfg, hyper)
    obs = {"depth": depth_of(hm, pose, cam), "pose": pose, "goal": jnp.array([3.0, 5.0]),
           "blocked": jnp.bool_(False), "humans_valid": jnp.array([True, False, False]),
           "humans_heading": jnp.full(3, -math.pi / 2), "humans_xy": jnp.zeros((3, 2))}
    st = snm.init(cfg, obs)
    if wall_ahead:  # closer than the camera's usable range (0.5 m): on the map as if seen on the way in
        st = st.replace(static_map=st.static_map.at[123:134, 134:138].set(True))  # map frame: start-anchored
    act = jax.jit(snm.act)  # (jax caches its trace per function: both calls share one program)
    for y in ys:
        st, a, info = act(cfg, st, {**obs, "humans_xy": jnp.array([[5.0, y], [0.0, 0.0], [0.0, 0.0]])})
    return int(a), bool(info["evaded"]), int(st.last)


def test_the_layer_steps_the_robot_out_of_a_humans_way_in_the_policy():
    from sncore.variants import variant_hyper

    plus, off = variant_hyper("socialnav_map_plus"), variant_hyper("socialnav_map_plus/no_safety")
    a_off, ev_off, _ = _plus_step(off, wall_ahead=False)
    assert a_off in (LEFT, RIGHT) and not ev_off  # the planner alone turns in place, in the human's way
    a, ev, last = _plus_step(plus, wall_ahead=False)
    assert a == FORWARD and ev  # the layer steps forward, out of its path
    # the no-dithering rule reads the planner's own last action, not the layer's (else the
    # planner's next turn back would count as a flip and keep the robot turning a full circle)
    assert last == a_off
    # with a wall 0.3 m ahead (in the robot's own frame: the map's heading is the world's here)
    # forward is no candidate: the planner's turn stays
    a_w, ev_w, _ = _plus_step(plus, wall_ahead=True)
    assert a_w in (LEFT, RIGHT) and not ev_w
    # a human standing 0.9 m away: by default judged like any other (forward keeps more clearance)
    assert _plus_step(plus, wall_ahead=False, ys=(5.9,) * 5)[:2] == (FORWARD, True)
    # with a walking speed and an even window, a human walking at it for five steps is judged on
    # its velocity over the window; one standing 0.9 m away, or stepping back and forth 0.07 m,
    # is left to the planner (its map holds it)
    walk = dataclasses.replace(plus, safe_min_speed=0.02, safe_window=4.0)
    assert _plus_step(walk, wall_ahead=False, ys=(6.4, 6.3, 6.2, 6.1, 6.0))[:2] == (FORWARD, True)
    for ys in [(5.9,) * 5, (5.9, 5.97, 5.9, 5.97, 5.9)]:
        a_s, ev_s, _ = _plus_step(walk, wall_ahead=False, ys=ys)
        assert a_s in (LEFT, RIGHT) and not ev_s, ys


def test_the_layers_settings_are_range_checked_by_name():
    from sncore.config import Hyper, PolicyConfig, parse_set

    cfg = PolicyConfig(horizon=4)
    Hyper().validate(cfg)  # the defaults hold for any horizon (steps beyond it count as the horizon)
    for bad, name in [(Hyper(safe_m=-0.1), "safe_m"), (Hyper(safe_m=5.5), "safe_m"),
                      (Hyper(safety_steps=-1.0), "safety_steps"), (Hyper(safety_steps=101.0), "safety_steps"),
                      (Hyper(safe_min_speed=-0.01), "safe_min_speed"), (Hyper(safe_min_speed=1.5), "safe_min_speed"),
                      (Hyper(safe_window=0.0), "safe_window"), (Hyper(safe_window=10.0), "safe_window")]:
        with pytest.raises(ValueError, match=name):
            bad.validate(cfg)
    assert parse_set(["safety=true", "safe_m=0.8"]).safe_m == 0.8
