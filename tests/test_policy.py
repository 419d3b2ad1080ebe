"""SocialNav-Map stages against closed forms, numpy.polyfit, hand-built cases and the NumPy reference."""

import math

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from envs.config import CameraConfig, EnvConfig, HumanConfig, SceneConfig
from envs.env import SocialNavEnv
from experiments.reference import ReferencePolicy
from sncore import coords, dynamic, prediction, projection
from sncore import policy as snm
from sncore import variants
from sncore.config import Hyper, PolicyConfig, parse_set
from tests.programs import jitted
from tests.test_raycast import _render_depth

CAM = CameraConfig(width=24, height=18)
PCFG = PolicyConfig.for_camera(CAM, map_cells=256, window_cells=64, max_humans=3)


# jitted as the policy calls it (op by op a call compiled ~100 small programs); the caster's as its tests jit it
_project_depth = jax.jit(projection.project_depth, static_argnums=(3,))


def depth_of(heights, pose, cam=CAM, res=0.05):
    return _render_depth(cam, jnp.asarray(heights), res, jnp.asarray(pose, jnp.float32),
                        jnp.zeros((1, 2)), jnp.zeros(1, bool), 0.3, 1.7)


@pytest.mark.parametrize("tilt", [0.0, 20.0])
def test_flat_floor_gives_no_obstacles(tilt):
    cam = CameraConfig(width=24, height=18, tilt_deg=tilt)
    cfg = PolicyConfig.for_camera(cam, map_cells=256, window_cells=64)
    hm = np.zeros((400, 400), np.float32)
    pose = jnp.array([10.0, 10.0, 0.4])
    obst, floor = _project_depth(depth_of(hm, pose, cam), pose, pose, cfg)
    assert not np.asarray(obst).any()
    assert np.asarray(floor).sum() > 20


@pytest.mark.parametrize("tilt,heading", [(0.0, 0.0), (0.0, 1.0), (15.0, -2.0)])
def test_wall_lands_at_its_range_and_bearing(tilt, heading):
    cam = CameraConfig(width=24, height=18, tilt_deg=tilt)
    cfg = PolicyConfig.for_camera(cam, map_cells=256, window_cells=64)
    res = 0.05
    n = 400
    hm = np.zeros((n, n), np.float32)
    start = np.array([10.013, 10.007, heading])  # off the cell grid: no rounding ties
    # a wall across the view at 2 m: cells whose projection on the heading exceeds 2 m
    ys, xs = np.mgrid[:n, :n] * res
    along = (xs - start[0]) * math.cos(heading) + (ys - start[1]) * math.sin(heading)
    hm[along >= 2.0] = 2.5
    pose = jnp.asarray(start, jnp.float32)
    obst, _ = _project_depth(depth_of(hm, pose, cam), pose, pose, cfg)
    rr, cc = np.nonzero(np.asarray(obst))
    assert len(rr) > 5
    # start-anchored map frame: the wall is at map x = centre + 2 m, whatever the heading
    half = cfg.map_cells // 2
    x_m = (cc - half) * res
    y_m = (rr - half) * res
    assert np.all(np.abs(x_m - 1.975) <= 0.08)
    # widest azimuth any pixel has (a tilted camera's top corners see wider than hfov / 2)
    f = cam.focal_px
    xs_ = (np.arange(cam.width) - (cam.width - 1) / 2) / f
    ys_ = (np.arange(cam.height) - (cam.height - 1) / 2) / f
    tau = math.radians(tilt)
    fov = np.abs(np.arctan2(xs_[None, :], math.cos(tau) - ys_[:, None] * math.sin(tau))).max()
    assert np.all(np.abs(np.arctan2(y_m, x_m)) <= fov + 0.05)
    # and the reference projects the same cells
    ref = ReferencePolicy(cfg)
    ref.reset({"pose": start, "humans_xy": np.zeros((1, 2))})
    ref.project(np.asarray(depth_of(hm, pose, cam)), start)
    # float32 here, float64 there: a few points round to the neighbouring cell
    diff = (ref.static_map != np.asarray(obst)).sum()
    assert diff <= 0.1 * np.asarray(obst).sum(), (diff, np.asarray(obst).sum())


def test_history_prediction_equals_polyfit():
    rng = np.random.default_rng(0)
    n, K, N = 10, 10, 6
    xy = rng.normal(size=(N, n, 2)).astype(np.float32)
    valid = rng.random((N, n)) > 0.3
    valid[0] = True
    valid[1] = False
    valid[1, -1] = True  # one point only: not enough
    pred, ok = prediction.history_prediction(jnp.asarray(xy), jnp.asarray(valid), K)
    pred, ok = np.asarray(pred), np.asarray(ok)
    t = np.arange(n)
    np.testing.assert_array_equal(pred[1], np.broadcast_to(xy[1, -1], (K, 2)))  # seen once: stands there
    for i in range(N):
        assert ok[i] == (valid[i].sum() >= 2)
        if not ok[i]:
            continue
        tk = n - 1 + np.arange(1, K + 1)
        for d in range(2):
            a, b = np.polyfit(t[valid[i]], xy[i, valid[i], d], 1)
            np.testing.assert_allclose(pred[i, :, d], a * tk + b, rtol=1e-4, atol=1e-4)


def test_orientation_and_fusion_weights():
    p = prediction.orientation_prediction(jnp.array([[1.0, 2.0]]), jnp.array([math.pi / 2]), 0.05, 10)
    np.testing.assert_allclose(np.asarray(p)[0, -1], [1.0, 2.5], atol=1e-6)
    wh, wo = prediction.fusion_weights(0.8, 0.5, 4)
    np.testing.assert_allclose(np.asarray(wh), [0.4, 0.2, 0.1, 0.05], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(wh + wo), 1.0)
    hist = jnp.full((1, 4, 2), 2.0)
    orient = jnp.full((1, 4, 2), 10.0)
    f = prediction.fuse(hist, jnp.array([True]), orient, 0.8, 0.5)
    wk = np.array([0.4, 0.2, 0.1, 0.05])
    np.testing.assert_allclose(np.asarray(f)[0, :, 0], wk * 2.0 + (1 - wk) * 10.0, rtol=1e-6)  # the blend
    f = prediction.fuse(hist, jnp.array([False]), orient, 0.8, 0.5)
    assert np.all(np.asarray(f) == 10.0)  # no history: orientation alone


def test_decay_removes_disk_exactly_after_t_decay_and_keeps_walls():
    M = 64
    layer = dynamic.empty_layer(M)
    layer = dynamic.stamp_disks(layer, jnp.array([[30.0, 20.0]]), jnp.array([5.0]), jnp.array([True]),
                                t=7, t_decay=5.0, max_r=10)
    disk = np.asarray(dynamic.active(layer, 7))
    yy, xx = np.mgrid[:M, :M]
    np.testing.assert_array_equal(disk, (xx - 30) ** 2 + (yy - 20) ** 2 <= 25)
    assert np.array_equal(np.asarray(dynamic.active(layer, 12)), disk)  # t - t_create = 5 <= T_decay
    assert not np.asarray(dynamic.active(layer, 13)).any()  # 6 > T_decay: gone


def _numpy_stamp(layer, centres, radii, mask, t, t_decay, max_r):
    """Every disk over every offset within max_r, as experiments/reference.py stamps (distances
    compared in float32, as the layer's radii are)."""
    out = np.array(layer, np.int64)
    M = out.shape[0]
    until = t + int(round(t_decay))
    for (x, y), rad, on in zip(np.asarray(centres, np.float64), np.asarray(radii), np.asarray(mask)):
        if not on:
            continue
        r0, c0 = int(np.round(np.float32(y))), int(np.round(np.float32(x)))
        for dr in range(-max_r, max_r + 1):
            for dc in range(-max_r, max_r + 1):
                if dr * dr + dc * dc <= max_r * max_r and np.float32(math.hypot(dr, dc)) <= np.float32(rad):
                    if 0 <= r0 + dr < M and 0 <= c0 + dc < M:
                        out[r0 + dr, c0 + dc] = max(out[r0 + dr, c0 + dc], until)
    return out


def test_stamping_matches_every_disk_over_the_largest_offset_table():
    """Only the disks that are on are scattered, over the smallest offset table that holds
    their radii: the same cells as scattering every disk over the max_r table, for mixed radii
    (integers, just above and below them, zero), masks, centres off the map and under vmap."""
    rng = np.random.default_rng(3)
    M, P, max_r = 96, 16, 10  # sparse enough that a missed cell is not covered by another disk
    cases = []
    for k in range(6):
        centres = rng.uniform(-6, M + 6, (P, 2)).astype(np.float32)
        radii = rng.choice([0.0, 1.0, 2.5, 4.99, 5.0, 5.01, 7.3, 10.0], P).astype(np.float32)
        radii[: k] = 0.5 * k  # the largest radius differs between cases: different tables
        if k < 3:  # largest radius not an integer (the table must round it up)
            radii = np.minimum(radii, [2.5, 4.99, 7.3][k])
        mask = rng.random(P) < [0.0, 0.1, 0.5, 0.9, 1.0, 0.3][k]
        layer = rng.integers(-1, 12, (M, M)).astype(np.int16)
        cases.append((layer, centres, radii, mask, 20 + k, float(k)))
    # the largest radius exactly a lattice distance, sqrt(10) = |(3, 1)|: 29 offsets lie inside it
    # and 8 on it, so a table cut at "< radius" ends inside the first chunk of 32 and loses them
    radii = np.full(P, np.float32(math.hypot(3, 1)), np.float32)
    cases.append((rng.integers(-1, 12, (M, M)).astype(np.int16), rng.uniform(0, M, (P, 2)).astype(np.float32),
                  radii, np.ones(P, bool), 26, 2.0))
    for layer, centres, radii, mask, t, td in cases:
        got = dynamic.stamp_disks(jnp.asarray(layer), jnp.asarray(centres), jnp.asarray(radii),
                                  jnp.asarray(mask), t, td, max_r)
        assert got.dtype == jnp.int16
        np.testing.assert_array_equal(np.asarray(got), _numpy_stamp(layer, centres, radii, mask, t, td, max_r))
    stack = [np.stack(a) for a in zip(*cases)]
    got = jax.jit(jax.vmap(lambda l, c, r, m, t, td: dynamic.stamp_disks(l, c, r, m, t, td, max_r)))(
        *(jnp.asarray(a) for a in stack))
    for k, (layer, centres, radii, mask, t, td) in enumerate(cases):
        np.testing.assert_array_equal(np.asarray(got[k]), _numpy_stamp(layer, centres, radii, mask, t, td, max_r))
    # more disks than one scatter chunk (16): 20 and 37 of 40 on, so the last chunk that runs
    # holds disks that are off (packed behind the ones that are on) and must stay off
    for n_on in (20, 37):
        centres = rng.uniform(0, M, (40, 2)).astype(np.float32)
        radii = rng.choice([0.0, 1.0, 2.5, 5.0], 40).astype(np.float32)
        mask = np.zeros(40, bool)
        mask[rng.choice(40, n_on, replace=False)] = True
        layer = rng.integers(-1, 12, (M, M)).astype(np.int16)
        got = dynamic.stamp_disks(jnp.asarray(layer), jnp.asarray(centres), jnp.asarray(radii),
                                  jnp.asarray(mask), 30, 4.0, max_r)
        np.testing.assert_array_equal(np.asarray(got), _numpy_stamp(layer, centres, radii, mask, 30, 4.0, max_r))


# (literal lengths, not INT16_STEPS: a wrong constant must not move the test with it)
@pytest.mark.parametrize("max_steps, t", [(500, 490), (31766, 31765), (31767, 31766), (33000, 32999),
                                          (40000, 39990)])
def test_the_dynamic_layer_holds_the_last_steps_of_the_longest_episode(max_steps, t):
    """The layer's dtype follows the episode length (int16 while every step plus T_decay fits:
    up to 32767 - 1001 = 31766 steps): a disk stamped near the end of the longest episode lives
    exactly T_decay (= 1000, the largest allowed) steps, as in an int64 NumPy layer."""
    cfg = PolicyConfig.for_env(EnvConfig(max_steps=max_steps))
    assert cfg.max_steps == max_steps
    assert dynamic.layer_dtype(max_steps) == (jnp.int16 if max_steps <= 31766 else jnp.int32)
    st = snm.init(snm.make_config(cfg), {"pose": jnp.zeros(3), "humans_xy": jnp.zeros((2, 2))})
    want = np.full(st.expire.shape, -1, np.int64)
    want[20, 30] = t + 1000
    layer = dynamic.stamp_disks(st.expire, jnp.array([[30.0, 20.0]]), jnp.array([0.5]), jnp.array([True]),
                                t=t, t_decay=1000.0, max_r=10)
    np.testing.assert_array_equal(np.asarray(layer).astype(np.int64), want)
    assert np.asarray(dynamic.active(layer, t + 1000))[20, 30] and not np.asarray(dynamic.active(layer, t + 1001)).any()


def test_an_expired_human_disk_leaves_the_wall_under_it_in_the_planners_obstacles():
    """Through the policy: a wall in the static map, a human standing on it at step 0 and gone
    after; once the disk expires the obstacle window holds exactly the wall again."""
    cfg = snm.make_config(PCFG, Hyper(t_decay=3.0))
    empty = jnp.zeros((CAM.height, CAM.width))  # no depth returns: the static map is left alone
    obs = _obs([5.0, 5.0, 0.0], [5.5, 5.0], empty)
    st = snm.init(cfg, obs)
    half = PCFG.map_cells // 2
    wall_row = half + 10  # 0.5 m to the robot's left, in map cells
    static = np.zeros((PCFG.map_cells,) * 2, bool)
    static[wall_row, half - 20:half + 20] = True
    st = st.replace(static_map=jnp.asarray(static))
    act = jax.jit(snm.act)
    seen = []
    for t in range(6):
        o = dict(obs)
        if t == 0:  # a human on the wall, 0.5 m left of the robot
            o["humans_xy"] = jnp.array([[5.0, 5.5], [0.0, 0.0], [0.0, 0.0]])
            o["humans_valid"] = jnp.array([True, False, False])
        st, _, info = act(cfg, st, o)
        r0, c0 = np.asarray(info["window_origin"])
        W = PCFG.window_cells
        seen.append((np.asarray(info["obstacles"]), static[r0:r0 + W, c0:c0 + W]))
    obst0, wall_w = seen[0]
    assert (obst0 & ~wall_w).sum() > 20  # the disk (and its predictions) beside the wall
    for t in (1, 2, 3):
        assert (seen[t][0] & ~seen[t][1]).any()  # alive through t_create + T_decay
    for t in (4, 5):  # expired: exactly the wall, every wall cell still there
        np.testing.assert_array_equal(seen[t][0], seen[t][1])
    assert seen[5][1].sum() == 40


def test_intermediate_goal_on_segment():
    a = jnp.array([32.0, 32.0])
    g = jnp.array([200.0, 100.0])
    ig = np.asarray(coords.intermediate_goal(a, g, 64, True))
    d = np.asarray(g - a)
    np.testing.assert_allclose(np.linalg.norm(ig - np.asarray(a)), 64 / 3, rtol=1e-5)
    cross = (ig - np.asarray(a))[0] * d[1] - (ig - np.asarray(a))[1] * d[0]
    assert abs(cross) < 1e-3
    inside = np.asarray(coords.intermediate_goal(a, jnp.array([40.0, 50.0]), 64, True))
    np.testing.assert_allclose(inside, [40.0, 50.0])
    # without the intermediate goal: where the way to the goal leaves the window, same bearing
    edge = np.asarray(coords.intermediate_goal(a, g, 64, False))
    np.testing.assert_allclose(edge, [60.0, 32.0 + 28.0 * 68.0 / 168.0], rtol=1e-5)
    cross = (edge - np.asarray(a))[0] * d[1] - (edge - np.asarray(a))[1] * d[0]
    assert abs(cross) < 1e-3
    behind = np.asarray(coords.intermediate_goal(a, jnp.array([-100.0, 20.0]), 64, False))
    np.testing.assert_allclose(behind, [3.0, 32.0 - 29.0 * 12.0 / 132.0], rtol=1e-5)


def test_world_map_roundtrip_and_rotation():
    start = jnp.array([3.0, 4.0, 0.7])
    p = jnp.array([[3.0 + math.cos(0.7), 4.0 + math.sin(0.7)]])  # 1 m straight ahead of the start
    m = np.asarray(coords.world_to_map(p, start, PCFG))[0]
    np.testing.assert_allclose(m, [PCFG.map_cells // 2 + 20, PCFG.map_cells // 2], atol=1e-4)
    np.testing.assert_allclose(np.asarray(coords.map_to_world(jnp.asarray(m), start, PCFG)), np.asarray(p[0]), atol=1e-5)


def _obs(pose, goal, depth):
    return {"pose": jnp.asarray(pose, jnp.float32), "goal": jnp.asarray(goal, jnp.float32), "depth": depth,
            "humans_xy": jnp.zeros((3, 2)), "humans_heading": jnp.zeros(3),
            "humans_valid": jnp.zeros(3, bool), "blocked": jnp.bool_(False)}


def test_turns_toward_a_goal_behind_it():
    cfg = snm.make_config(PCFG)
    hm = np.zeros((200, 200), np.float32)
    for heading, want in [(0.3, 2), (-0.3, 3)]:  # goal behind, slightly to the left / right
        pose = [5.0, 5.0, heading]
        goal = [3.0, 5.0 + (0.3 if heading > 0 else -0.3)]
        obs = _obs(pose, goal, depth_of(hm, pose))
        st = snm.init(cfg, obs)
        _, a, info = jax.jit(snm.act)(cfg, st, obs)
        assert int(a) == want


@pytest.fixture(scope="module")
def door_env():
    """A 6.4 m plan: a wall across the middle with one door, no humans."""
    n = 128
    hm = np.zeros((n, n), np.float32)
    hm[:2] = hm[-2:] = hm[:, :2] = hm[:, -2:] = 2.5
    hm[:, 63:65] = 2.5
    hm[90:108, 63:65] = 0.0  # the door: y in [4.5, 5.4) m
    cfg = EnvConfig(scene=SceneConfig(size_m=6.4, geodesic_min_m=2.0, geodesic_max_m=8.0, furniture=0),
                    camera=CAM, humans=HumanConfig(fixed_count=0, min_humans=0, max_humans=1), max_steps=150)
    return SocialNavEnv(cfg, heights=hm)


def test_goes_round_a_wall_through_its_door(door_env):
    env = door_env
    # a window that holds the detour (the local minimum of a smaller one is a known limit)
    cfg = snm.make_config(PolicyConfig.for_camera(CAM, map_cells=256, window_cells=128, max_humans=3))
    s = jitted(env, "reset")(jax.random.PRNGKey(0))
    sim = s.pipeline_state
    start = jnp.array([1.5, 1.5, 0.0])
    goal = jnp.array([5.0, 1.5])
    sim = sim.replace(pose=start, ep=sim.ep.replace(start=start, goal=goal))
    s = s.replace(pipeline_state=sim, obs=env.observe(sim))
    st = snm.init(cfg, s.obs)
    act, step = jax.jit(snm.act), jitted(env, "step")
    poses = []
    for _ in range(150):
        st, a, _ = act(cfg, st, s.obs)
        s = step(s, a)
        poses.append(np.asarray(s.pipeline_state.pose))
        if bool(s.pipeline_state.done):
            break
    poses = np.array(poses)
    assert env.success(s.pipeline_state), poses[-1]
    crossing = poses[np.argmax(poses[:, 0] > 3.2)]
    assert 4.5 <= crossing[1] <= 5.4  # through the door, not through the wall


def test_actions_match_reference(door_env):
    """Same observation sequences into both; actions agree on >= 95% of steps."""
    env = SocialNavEnv(EnvConfig(scene=SceneConfig(size_m=6.4, geodesic_min_m=1.5, geodesic_max_m=6.0, furniture=3),
                                 camera=CAM, humans=HumanConfig(max_humans=3, min_humans=2, area_per_human_m2=10.0),
                                 max_steps=60))
    cfg = snm.make_config(PCFG)
    act, step, reset = jax.jit(snm.act), jitted(env, "step"), jitted(env, "reset")
    agree = total = 0
    for e in range(4):
        s = reset(jax.random.PRNGKey(100 + e))
        st = snm.init(cfg, s.obs)
        ref = ReferencePolicy(PCFG, fmm_order=1)  # the same discretisation as sncore.eikonal
        ref.reset(jax.tree_util.tree_map(np.asarray, s.obs))
        for _ in range(env.cfg.max_steps):
            st, a, _ = act(cfg, st, s.obs)
            ra, _ = ref.step(jax.tree_util.tree_map(np.asarray, s.obs))
            agree += int(a) == ra
            total += 1
            s = step(s, a)  # the JAX policy drives; both see the same observations
            if bool(s.pipeline_state.done):
                break
    assert total > 60
    print(f"actions agree on {agree}/{total} steps")
    assert agree / total >= 0.95, (agree, total)


def test_hyperparameters_are_traced_and_validated():
    traces = []

    def f(cfg, st, obs):
        traces.append(1)
        return snm.act(cfg, st, obs)

    f = jax.jit(f)
    hm = np.zeros((200, 200), np.float32)
    obs = _obs([5.0, 5.0, 0.0], [8.0, 5.0], depth_of(hm, [5.0, 5.0, 0.0]))
    for h in [Hyper(), Hyper(r_human=0.4, alpha=0.7), Hyper(fusion=False)]:
        cfg = snm.make_config(PCFG, h)
        f(cfg, snm.init(cfg, obs), obs)
    assert len(traces) == 1
    with pytest.raises(ValueError, match=r"alpha must be in \[0.0, 1.0\]"):
        snm.make_config(PCFG, Hyper(alpha=2.0))
    with pytest.raises(ValueError, match="unknown hyperparameter"):
        parse_set(["radius=1"])
    assert float(parse_set(["r_human=0.3", "fusion=false"]).r_human) == 0.3


def _walking_human_obs(t, pose=(5.0, 5.0, 0.0)):
    """One human walking +x at 0.1 m/step from (6, 6) while facing +y (history and heading
    disagree), seen on an empty floor."""
    hm = np.zeros((200, 200), np.float32)
    o = _obs(list(pose), [9.0, 5.0], depth_of(hm, list(pose)))
    o["humans_xy"] = jnp.array([[6.0 + 0.1 * t, 6.0], [0.0, 0.0], [0.0, 0.0]])
    o["humans_heading"] = jnp.array([math.pi / 2, 0.0, 0.0])
    o["humans_valid"] = jnp.array([True, False, False])
    return o


def _run_variant(variant, steps=6):
    cfg = variants.config(PCFG, variant, {"d_step": 0.1})
    st = snm.init(cfg, _walking_human_obs(0))
    act = jax.jit(snm.act)
    for t in range(steps):
        st, _, info = act(cfg, st, _walking_human_obs(t))
    return st, info, cfg


def _layer_at(st, cfg, xy):
    cell = np.round(np.asarray(coords.world_to_map(jnp.asarray(xy), st.start, cfg.shapes))).astype(int)
    act_ = np.asarray(dynamic.active(st.expire, st.t - 1))
    return act_[cell[..., 1], cell[..., 0]]


def test_variant_without_dynamic_obstacles_keeps_the_layer_empty():
    st, info, _ = _run_variant("socialnav_map/no_dynamic_obstacles")
    assert not np.asarray(info["dynamic"]).any()
    assert not np.asarray(dynamic.active(st.expire, st.t - 1)).any()
    st, info, _ = _run_variant("socialnav_map")
    assert np.asarray(info["dynamic"]).any()  # the same scene does stamp with the full method


def test_variant_without_fusion_stamps_both_predictions():
    # history says +x (0.1 m/step), heading says +y: at k = 10 they are ~1.4 m apart
    far_hist = np.array([6.0 + 0.1 * 5 + 1.0, 6.0])  # where history puts the human 10 steps on
    far_orient = np.array([6.0 + 0.1 * 5, 6.0 + 1.0])  # where its heading does
    st, _, cfg = _run_variant("socialnav_map/no_fusion")
    assert _layer_at(st, cfg, far_hist) and _layer_at(st, cfg, far_orient)
    st, info, cfg = _run_variant("socialnav_map")  # fused: one trajectory between the two
    fused_end = np.asarray(info["pred_fused"])[0, -1]
    assert _layer_at(st, cfg, fused_end)
    assert not (_layer_at(st, cfg, far_hist) and _layer_at(st, cfg, far_orient))
    st, _, cfg = _run_variant("socialnav_map/no_history")
    assert _layer_at(st, cfg, far_orient) and not _layer_at(st, cfg, far_hist)
    st, _, cfg = _run_variant("socialnav_map/no_orientation")
    assert _layer_at(st, cfg, far_hist) and not _layer_at(st, cfg, far_orient)


def test_variant_without_intermediate_goal_keeps_the_bearing():
    hm = np.zeros((400, 400), np.float32)
    pose = [5.0, 5.0, 0.0]
    obs = _obs(pose, [15.0, 9.0], depth_of(hm, pose))  # 10.8 m away: outside the 3.2 m window
    out = {}
    for v in ["socialnav_map", "socialnav_map/no_intermediate_goal"]:
        cfg = variants.config(PCFG, v)
        _, _, info = jax.jit(snm.act)(cfg, snm.init(cfg, obs), obs)
        r0, c0 = np.asarray(info["window_origin"])
        g = np.asarray(info["goal_window"]) + [c0, r0]
        a = np.asarray(coords.world_to_map(jnp.asarray(pose[:2], jnp.float32), jnp.asarray(pose, jnp.float32), PCFG))
        out[v] = (g - a, g - [c0, r0])
    bearing = math.atan2(4.0, 10.0)
    for v, (d, gw) in out.items():
        assert math.atan2(d[1], d[0]) == pytest.approx(bearing, abs=0.03), v
    assert np.linalg.norm(out["socialnav_map"][0]) == pytest.approx(PCFG.window_cells / 3, abs=0.5)
    # without: on the window's edge (x at its limit), further than W / 3
    assert out["socialnav_map/no_intermediate_goal"][1][0] == pytest.approx(PCFG.window_cells - 4, abs=1e-3)
