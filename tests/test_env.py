"""The simulator: determinism, geometry invariants over long rollouts, metrics, interfaces."""


import numpy as np
import pytest

import jax
import jax.numpy as jnp

from envs.baselines.astar import astar
from envs.config import CameraConfig, EnvConfig, HumanConfig, SceneConfig
from envs.env import FORWARD, STOP, SocialNavEnv
from envs.floorplan import load_map_file
from envs.rollout import rollout_batch
from tests.programs import jitted, stacked, stepped

SMALL = EnvConfig(scene=SceneConfig(size_m=6.4, geodesic_min_m=1.5, geodesic_max_m=6.0, furniture=4),
                  camera=CameraConfig(width=16, height=12),
                  humans=HumanConfig(max_humans=3, min_humans=2, area_per_human_m2=8.0),
                  max_steps=120)


@pytest.fixture(scope="module")
def env():
    return SocialNavEnv(SMALL)


# The random actions of the rollouts: mostly forward, never stop (numpy draws; the episodes are
# the keys' as ever).
RANDOM_P = [0.0, 0.7, 0.15, 0.15]


@pytest.fixture(scope="module")
def random_rollouts(env):
    """8 episodes x 120 steps of mostly-forward random actions: poses, humans, episodes (stepped
    by the module's one jitted reset and step: tests/programs.py)."""
    rng = np.random.default_rng(0)
    eps, traces = [], []
    for key in jax.random.split(jax.random.PRNGKey(0), 8):
        first, tr = stepped(env, key, rng.choice(4, env.cfg.max_steps, p=RANDOM_P),
                            lambda prev, s: (s.pose, s.humans.xy, s.done))
        eps.append(first.pipeline_state.ep)
        traces.append(tr)
    poses, hxy, done = stacked(traces)
    return stacked(eps), poses, hxy, done


@pytest.fixture(scope="module")
def drawn(env):
    """64 episodes as reset draws them (no steps): the samplers' outputs."""
    reset = jitted(env, "reset")
    return stacked([reset(k).pipeline_state.ep for k in jax.random.split(jax.random.PRNGKey(1), 64)])


def test_sampled_speeds_and_headings_cover_their_ranges(drawn, env):
    """Each human's speed is uniform in [speed_lo, speed_hi] x step_m (m/step) and the start
    heading uniform in [-pi, pi]: in range, spread over it, centred (a wrong unit, range or
    distribution fails one of these)."""
    hc = env.cfg.humans
    v = drawn.human_speed.ravel() / hc.step_m  # m/s-like multiples of the step: [E * N]
    lo, hi = hc.speed_lo, hc.speed_hi
    assert v.min() >= lo - 1e-6 and v.max() <= hi + 1e-6
    assert v.min() < lo + 0.1 * (hi - lo) and v.max() > hi - 0.1 * (hi - lo)
    assert abs(v.mean() - (lo + hi) / 2) < 0.04  # 192 draws: 5 standard errors
    th = drawn.start[:, 2]
    assert th.min() >= -np.pi and th.max() <= np.pi
    assert th.min() < -2.5 and th.max() > 2.5
    assert abs(np.cos(th).mean()) < 0.3 and abs(np.sin(th).mean()) < 0.3  # 64 draws: 3.4 s.e.


def test_sampled_routes_keep_the_drawing_rules(drawn):
    """The humans' waypoints as episode.py draws them: a route's first waypoint more than 2 m
    from the robot's start and more than 1.2 m from every other human's first, each later
    waypoint more than 2 m from the one before (so a human walks, not shuffles)."""
    checked = 0
    for e in np.flatnonzero(drawn.ok):
        wp = drawn.human_wp[e][drawn.human_valid[e]]  # [n, K, 2]
        assert (np.linalg.norm(wp[:, 0] - drawn.start[e, :2], axis=-1) > 2.0).all()
        assert (np.linalg.norm(np.diff(wp, axis=1), axis=-1) > 2.0).all()
        d = np.linalg.norm(wp[:, None, 0] - wp[None, :, 0], axis=-1)
        assert (d[~np.eye(len(wp), dtype=bool)] > 1.2).all()
        checked += 1
    assert checked >= 48


def exact_clearance(occ, res, xy):
    """Distance from each point xy[..., 2] to the nearest occupied cell square (m)."""
    ys, xs = np.nonzero(occ)
    cx, cy = xs * res, ys * res
    p = xy.reshape(-1, 2)
    dx = np.maximum(np.abs(p[:, None, 0] - cx[None]) - res / 2, 0)
    dy = np.maximum(np.abs(p[:, None, 1] - cy[None]) - res / 2, 0)
    return np.sqrt(dx * dx + dy * dy).min(axis=1).reshape(xy.shape[:-1])


def test_clearance_is_the_capped_distance_to_the_nearest_occupied_cell_centre():
    """Against a brute force over every occupied cell (float64): exact to float32 rounding, capped
    at cap_cells, free beyond the grid's edges, cap everywhere on an empty grid."""
    from envs.geometry import clearance

    rng = np.random.default_rng(3)
    for (H, W), dens, cap in (((23, 31), 0.04, 7), ((40, 17), 0.01, 24), ((9, 9), 0.3, 3), ((12, 20), 0.0, 5)):
        occ = rng.random((H, W)) < dens
        occ[H // 2, -1] = dens > 0  # one on the edge
        got = np.asarray(jax.jit(lambda o: clearance(o, 0.05, cap_cells=cap))(jnp.asarray(occ)))
        rr, cc = np.mgrid[:H, :W]
        ys, xs = np.nonzero(occ)
        d = np.full((H, W), np.inf) if not len(ys) else np.sqrt(
            (rr[..., None] - ys) ** 2.0 + (cc[..., None] - xs) ** 2.0).min(-1)
        np.testing.assert_allclose(got, np.minimum(d, cap) * 0.05, rtol=1e-6, atol=0)
        assert (got < cap * 0.05).any() == bool(len(ys))


def test_same_key_same_episode_and_different_key_different_layout(env):
    r = jitted(env, "reset")
    a, b = r(jax.random.PRNGKey(3)), r(jax.random.PRNGKey(3))
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    c = r(jax.random.PRNGKey(4))
    assert not np.array_equal(np.asarray(a.pipeline_state.ep.heights), np.asarray(c.pipeline_state.ep.heights))


def test_episodes_are_valid(random_rollouts, env):
    eps, poses, _, _ = random_rollouts
    res = env.res
    for i in range(len(eps.ok)):
        assert eps.ok[i]
        occ = eps.heights[i] > 0
        start = eps.start[i]
        assert exact_clearance(occ, res, start[None, :2])[0] >= env.cfg.robot.radius_m
        assert exact_clearance(occ, res, eps.goal[i][None])[0] >= env.cfg.robot.radius_m
        assert SMALL.scene.geodesic_min_m <= eps.geodesic_m[i] <= SMALL.scene.geodesic_max_m
        # geodesic is at least the straight line
        assert eps.geodesic_m[i] >= np.linalg.norm(start[:2] - eps.goal[i]) - 1e-4
        assert 2 <= eps.human_valid[i].sum() <= 3


def test_no_body_overlaps_a_wall_over_long_rollouts(random_rollouts, env):
    eps, poses, hxy, _ = random_rollouts
    for i in range(len(eps.ok)):
        occ = eps.heights[i] > 0
        rob = exact_clearance(occ, env.res, poses[i, :, :2])
        assert rob.min() >= env.cfg.robot.radius_m - 1e-5
        hv = eps.human_valid[i]
        hum = exact_clearance(occ, env.res, hxy[i][:, hv])
        assert hum.min() >= env.cfg.humans.radius_m - 1e-5
    # and the humans do walk
    assert np.linalg.norm(np.diff(hxy, axis=1), axis=-1).sum(axis=1).max() > 1.0


def test_humans_keep_apart(random_rollouts, env):
    eps, _, hxy, _ = random_rollouts
    closest = np.inf
    for i in range(len(eps.ok)):
        h = hxy[i][:, eps.human_valid[i]]
        d = np.linalg.norm(h[:, :, None] - h[:, None, :], axis=-1)
        n = h.shape[1]
        d[:, np.arange(n), np.arange(n)] = np.inf
        closest = min(closest, d.min())
    # bodies (0.3 m radius) never overlap: every move is checked against the positions already
    # decided this step, so no two centres come within 2 r + 5 cm (they start >= 1.2 m apart)
    assert closest >= 2 * env.cfg.humans.radius_m + 0.05 - 1e-5, closest


def test_environments_built_alike_are_equal_and_share_their_programs(env):
    """Equal config, depth and held arrays (by content) make equal environments, so a second
    command's environment is served the first one's programs; any difference, a single map
    cell included, makes another environment and another program."""
    import dataclasses

    from envs import rollout
    from envs.baselines.astar import astar

    twin = SocialNavEnv(SMALL)
    assert twin == env and hash(twin) == hash(env) and twin is not env
    assert twin.without_depth() == env.without_depth() != env
    assert SocialNavEnv(dataclasses.replace(SMALL, max_steps=SMALL.max_steps + 1)) != env
    hm = np.zeros((128, 128), np.float32)
    wall = hm.copy()
    wall[40, 70] = 2.5
    fixed = SocialNavEnv(SMALL, heights=hm)
    assert fixed == SocialNavEnv(SMALL, heights=hm.copy()) and fixed != env
    assert fixed != SocialNavEnv(SMALL, heights=wall)
    pol = astar(env.res)
    assert rollout._programs(twin, pol, False, 2, 1) is rollout._programs(env, pol, False, 2, 1)
    assert rollout._programs(fixed, pol, False, 2, 1) is not rollout._programs(env, pol, False, 2, 1)


def test_step_compiles_once(env):
    traces = []

    def step(s, a):
        traces.append(1)
        return env.step(s, a)

    step = jax.jit(step)
    s = jitted(env, "reset")(jax.random.PRNGKey(0))
    for a in [1, 2, 3, 1, 0]:
        s = step(s, jnp.int32(a))
    assert len(traces) == 1
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree_util.tree_leaves(s.obs)
               if np.asarray(x).dtype.kind == "f")


def test_collision_ends_episode(env):
    s = jitted(env, "reset")(jax.random.PRNGKey(1))
    sim = s.pipeline_state
    hs = sim.humans.replace(xy=sim.humans.xy.at[0].set(sim.pose[:2] + jnp.array([0.3, 0.0])),
                            stand=jnp.full_like(sim.humans.stand, 50))
    s = s.replace(pipeline_state=sim.replace(humans=hs))
    s2 = jitted(env, "step")(s, jnp.int32(2))
    assert bool(s2.pipeline_state.collided) and bool(s2.pipeline_state.done)
    assert not bool(env.success(s2.pipeline_state))
    # once done, nothing moves
    s3 = jitted(env, "step")(s2, jnp.int32(FORWARD))
    np.testing.assert_array_equal(np.asarray(s3.pipeline_state.pose), np.asarray(s2.pipeline_state.pose))


def test_stop_at_goal_is_success(env):
    s = jitted(env, "reset")(jax.random.PRNGKey(2))
    sim = s.pipeline_state
    far = sim.humans.replace(stand=jnp.full_like(sim.humans.stand, 50))
    sim = sim.replace(pose=sim.pose.at[:2].set(sim.ep.goal + jnp.array([0.1, 0.0])), humans=far)
    s2 = jitted(env, "step")(s.replace(pipeline_state=sim), jnp.int32(STOP))
    ok = np.linalg.norm(np.asarray(s2.pipeline_state.humans.xy - s2.pipeline_state.pose[:2]), axis=-1).min() > 0.55
    assert bool(s2.pipeline_state.done)
    assert bool(env.success(s2.pipeline_state)) == ok


@pytest.fixture(scope="module")
def astar_record(env):
    """8 recorded A* episodes (3 slots: the program the no-depth test below compiles, one fewer to
    build), and their keys."""
    keys = jax.random.split(jax.random.PRNGKey(11), 8)
    return keys, rollout_batch(env, astar(env.res), keys, record=True, slots=3)


def test_astar_rollouts_invariants_and_no_human_success(env, astar_record):
    keys, out = astar_record
    m = out["metrics"]
    assert np.all(m["SPL"] <= m["SR"] + 1e-6)
    assert np.all((m["PSC"] >= 0) & (m["PSC"] <= 1))
    assert np.all(m["SR"] * m["H_Coll"] == 0)  # a collision is never a success
    quiet = SocialNavEnv(EnvConfig(scene=SMALL.scene, camera=SMALL.camera, max_steps=SMALL.max_steps,
                                   humans=HumanConfig(fixed_count=0, min_humans=0, max_humans=1)))
    out = rollout_batch(quiet, astar(quiet.res), keys)
    assert out["metrics"]["SR"].mean() >= 0.85
    assert np.all(out["metrics"]["PSC"] == 1.0) and not out["collided"].any()


def test_policies_that_never_read_depth_run_without_the_camera_and_the_same_episodes(env):
    """A policy with ``reads_depth=False`` runs on ``env.without_depth()``: per-episode results
    and whole trajectories identical to the run that renders every step, and no depth in its
    observations (a policy that reads it anyway fails instead of seeing zeros)."""
    keys = jax.random.split(jax.random.PRNGKey(5), 6)
    pol = astar(env.res)
    assert pol.reads_depth is False
    blind = rollout_batch(env, pol, keys, record=True, slots=3)
    seen = rollout_batch(env, pol._replace(reads_depth=True), keys, record=True, slots=3)
    for k in ("success", "collided", "steps", "path_m", "robot", "humans", "actions"):
        np.testing.assert_array_equal(blind[k], seen[k], err_msg=k)
    # (traced, not run: only the observation's keys matter here)
    assert "depth" not in jax.eval_shape(env.without_depth().reset, keys[0]).obs
    assert env.without_depth() is env.without_depth()
    assert "depth" in jax.eval_shape(env.reset, keys[0]).obs

    def peeking(params, obs, sim):
        return obs["depth"].sum()

    with pytest.raises(KeyError, match="depth"):
        rollout_batch(env, pol._replace(init=peeking, reads_depth=False), keys[:2])


def test_episode_fields_are_the_geodesic_fields_of_the_goal_and_of_the_used_humans_waypoints(env):
    """The goal field and every used human's route fields equal a direct solve from the goal /
    waypoint cell (the episode sampler skips only solves whose result it never uses)."""
    from envs.episode import coarse_factor
    from envs.geometry import clearance
    from sncore.eikonal import distance_field

    cfg, res = env.cfg, env.res
    f = coarse_factor(cfg)
    eps = stacked([jitted(env, "reset")(k).pipeline_state.ep for k in jax.random.split(jax.random.PRNGKey(9), 6)])
    solve = jax.jit(distance_field)
    n_used = 0
    for i in range(6):
        ep = jax.tree_util.tree_map(lambda x: x[i], eps)
        if not bool(ep.ok):
            continue
        clear = clearance(ep.heights > 0, res)
        walk_r = clear - 1.4143 * res >= cfg.robot.radius_m
        g = np.round(np.asarray(ep.goal) / res).astype(int)
        src = jnp.zeros(walk_r.shape, bool).at[g[1], g[0]].set(True)
        np.testing.assert_array_equal(np.asarray(ep.goal_field), np.asarray(solve(walk_r, src)))
        cw = (clear - 1.4143 * res >= cfg.humans.radius_m)[::f, ::f]
        for n in np.nonzero(np.asarray(ep.human_valid))[0]:
            for k in range(ep.human_wp.shape[1]):
                c = np.round(np.asarray(ep.human_wp[n, k]) / (f * res)).astype(int)
                src = jnp.zeros(cw.shape, bool).at[c[1], c[0]].set(True)
                np.testing.assert_array_equal(np.asarray(ep.human_fields[n, k]), np.asarray(solve(cw, src)))
                n_used += 1
    assert n_used >= 6


def test_brax_wrappers_keep_the_dynamics_and_count_the_episode(env):
    from brax.envs.wrappers.training import EpisodeWrapper, EvalWrapper, VmapWrapper

    L = 4
    w = EvalWrapper(VmapWrapper(EpisodeWrapper(env, episode_length=L, action_repeat=1)))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    reset_w, step_w = jax.jit(w.reset), jax.jit(w.step)
    # the bare environment: the module's jitted reset and step, one episode at a time (so the
    # wrappers' vmapped batch must also give each episode's own bits)
    reset_e = lambda ks: stacked([jitted(env, "reset")(k) for k in ks])  # noqa: E731
    step_e = lambda ss, acts: stacked([jitted(env, "step")(jax.tree_util.tree_map(lambda x: x[i], ss), a)  # noqa: E731
                                       for i, a in enumerate(acts)])
    sw, se = reset_w(keys), reset_e(keys)
    np.testing.assert_array_equal(np.asarray(sw.obs["depth"]), np.asarray(se.obs["depth"]))
    acts = jnp.array([FORWARD, 2], jnp.int32)  # forward, turn left
    total = np.zeros(2)
    for i in range(L):
        sw, se = step_w(sw, acts), step_e(se, acts)
        # the same simulator underneath: identical observations and rewards every step
        np.testing.assert_array_equal(np.asarray(sw.obs["depth"]), np.asarray(se.obs["depth"]))
        np.testing.assert_array_equal(np.asarray(sw.obs["pose"]), np.asarray(se.obs["pose"]))
        np.testing.assert_array_equal(np.asarray(sw.reward), np.asarray(se.reward))
        total += np.asarray(se.reward)
        # EpisodeWrapper truncates at episode_length: done only on the last step (no episode ends earlier here)
        assert bool(np.all(np.asarray(sw.done) == (1.0 if i == L - 1 else np.asarray(se.done))))
    m = sw.info["eval_metrics"]
    np.testing.assert_allclose(np.asarray(m.episode_metrics["reward"]), total, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(m.episode_steps), [L, L])
    assert not np.asarray(m.active_episodes).any()  # both episodes counted as finished


def test_map_files(tmp_path):
    from PIL import Image

    occ = np.zeros((40, 60), bool)
    occ[:, 30] = True
    occ[18:24, 30] = False
    Image.fromarray(np.where(occ, 0, 255).astype(np.uint8)).save(tmp_path / "m.png")
    np.save(tmp_path / "m.npy", occ)
    a = load_map_file(tmp_path / "m.png", 0.05)
    b = load_map_file(tmp_path / "m.npy", 0.05)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (40, 60) and a[0].min() == 2.5 and a[20, 10] == 0
    with pytest.raises(ValueError, match="no such file"):
        load_map_file(tmp_path / "none.png", 0.05)
    with pytest.raises(ValueError, match="map-resolution"):
        load_map_file(tmp_path / "m.png", 1.0)
    np.save(tmp_path / "full.npy", np.ones((40, 40), bool))
    with pytest.raises(ValueError, match="no free space"):
        load_map_file(tmp_path / "full.npy", 0.05)
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="cannot read"):
        load_map_file(tmp_path / "bad.png", 0.05)
    np.save(tmp_path / "f.npy", np.zeros((40, 40), np.float32))
    with pytest.raises(ValueError, match="bool"):
        load_map_file(tmp_path / "f.npy", 0.05)
    # truncated files (a copy cut short) are refused naming the file
    for name in ("m.npy", "m.png"):
        cut = tmp_path / f"cut-{name}"
        cut.write_bytes((tmp_path / name).read_bytes()[:-40])
        with pytest.raises(ValueError, match=rf"--map {cut}: cannot read file"):
            load_map_file(cut, 0.05)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match=r"camera.hfov_deg must be in \[10.0, 170.0\]"):
        CameraConfig(hfov_deg=200.0)
    with pytest.raises(ValueError, match="humans.speed_hi"):
        HumanConfig(speed_lo=1.0, speed_hi=0.5)
    with pytest.raises(ValueError, match="scenario must be one of"):
        SceneConfig(scenario="castle")


def test_visibility_respects_fov_range_and_walls(env):
    s = jitted(env, "reset")(jax.random.PRNGKey(5))
    sim = s.pipeline_state
    hm = jnp.zeros_like(sim.ep.heights).at[:, 70:72].set(2.5)  # a wall at x = 3.5 m
    pose = jnp.array([2.0, 3.0, 0.0])
    xy = jnp.array([[3.0, 3.0], [2.0, 4.5], [5.0, 3.0]])  # ahead; to the side (out of view); behind the wall
    vis = lambda hm, pose, xy: np.asarray(env.visible(sim.replace(  # noqa: E731
        ep=sim.ep.replace(heights=hm, human_valid=jnp.ones(len(xy), bool)), pose=pose,
        humans=sim.humans.replace(xy=xy, present=jnp.ones(len(xy), bool)))))
    np.testing.assert_array_equal(vis(hm, pose, xy), [True, False, False])
    # range (camera.max_depth_m = 5 m), on an open floor: 4.8 m ahead seen, 5.3 m ahead not
    assert env.cfg.camera.max_depth_m == 5.0
    open_floor = jnp.zeros_like(sim.ep.heights)
    far = jnp.array([[5.3, 3.0], [5.8, 3.0], [0.5, 3.0]])  # 4.8 m, 5.3 m ahead; 0 m (the robot's spot)
    np.testing.assert_array_equal(vis(open_floor, jnp.array([0.5, 3.0, 0.0]), far), [True, False, True])


def _gaps(robot, humans, on):
    """Body-to-body distance (m) from the robot's 0.25 m disk to the nearest of the humans' 0.3 m
    disks: robot [..., 3], humans [..., N, 2], on bool[..., N]; inf without one."""
    d = np.linalg.norm(humans - robot[..., None, :2], axis=-1) - 0.55
    return np.where(on, d, np.inf).min(-1)


def _social_want(env, key, r, h, on, actions, success, collided, occ):
    """The social metrics of one episode recomputed in NumPy: ``r`` [n + 1, 3] the robot's poses,
    ``h`` [n + 1, N, 2] the humans', ``on`` [n + 1, N] whether each is there, ``actions`` [n], the
    outcome flags and the floor plan; the goal's field of the episode's reset tells stuck from a
    time-out. Returns {metric: value}."""
    from scipy.ndimage import distance_transform_edt

    mc, res, n = env.cfg.metrics, env.res, len(actions)
    gap = _gaps(r, h, on)  # [n + 1]: the start, then after each step
    moved = np.linalg.norm(np.diff(r[:, :2], axis=0), axis=-1)
    want = {"near_steps": (gap[1:] < mc.space_inner_m).sum(), "personal_steps": (gap[1:] < mc.space_outer_m).sum(),
            "freezing_steps": ((moved == 0) & (gap[1:] < mc.freeze_m)).sum(),
            "turning_rad": np.abs((np.diff(r[:, 2]) + np.pi) % (2 * np.pi) - np.pi).sum(),
            "turns_per_m": np.isin(actions, (2, 3)).sum() / max(moved.sum(), env.cfg.robot.forward_m)}
    # time-to-collision: each step's displacements extrapolated, the quadratic's first root
    p = h[1:] - r[1:, None, :2]
    v = np.diff(h, axis=0) - np.diff(r[:, :2], axis=0)[:, None]
    a, b, c = (v * v).sum(-1), 2 * (p * v).sum(-1), (p * p).sum(-1) - 0.55 ** 2
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.where((a > 0) & (b < 0) & (disc >= 0), (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
    ttc = np.where(c <= 0, 0.0, root)
    want["min_ttc_steps"] = min(np.where(on[1:], ttc, np.inf).min(initial=np.inf), mc.ttc_cap_steps)
    # the closest wall: the robot's cell's clearance (to the nearest occupied cell's centre, capped)
    clear = np.minimum(distance_transform_edt(~occ), 24) * res
    rc = np.clip(np.round(r[:, :2] / res).astype(int), 0, np.array(occ.shape[::-1]) - 1)
    want["min_wall_m"] = clear[rc[:, 1], rc[:, 0]].min()
    # the outcome, and who closed the gap when there was a collision
    start = gap[0] < 0
    want["collision_at_start"] = float(start or (collided and n == 1))
    who = "none"
    if collided:
        alone_r, alone_h = _gaps(r[n], h[n - 1], on[n - 1]) < 0, _gaps(r[n - 1], h[n], on[n]) < 0
        who = "start" if start else ("robot" if alone_r and not alone_h else "human" if alone_h and not alone_r
                                     else "both")
    want["collision_by"] = ("none", "robot", "human", "both", "start").index(who)
    want["time_to_goal_steps"] = n if success else np.inf
    if success:
        want["outcome"] = "success"
    elif collided:
        want["outcome"] = "collision"
    elif actions[-1] == STOP:
        want["outcome"] = "stopped_short"
    else:
        assert n == env.cfg.max_steps
        field = np.asarray(jitted(env, "reset")(key).pipeline_state.ep.goal_field)
        gm = np.array([field[y, x] * res if field[y, x] < 5e5 else np.inf for x, y in rc])
        best, last = gm[0], 0
        for t in range(1, n + 1):
            if gm[t] <= best - mc.stuck_m:
                best, last = gm[t], t
        want["outcome"] = "stuck" if n - last >= mc.stuck_steps else "timeout"
    return want


def _check_social(m, e, want):
    from envs.metrics import OUTCOMES

    for k, v in want.items():
        got = OUTCOMES[int(m[k][e])] if k == "outcome" else float(m[k][e])
        assert got == (v if k == "outcome" else pytest.approx(float(v), rel=1e-4, abs=1e-5)), (e, k, got, v)


def test_social_metrics_recompute_from_the_saved_trajectories(env, astar_record):
    """Every social metric of the pool's recorded A* episodes, recomputed in NumPy from the saved
    trajectories (poses, humans, actions, the floor plan)."""
    keys, out = astar_record
    seen = set()
    for e in range(len(keys)):
        n = int(out["steps"][e])
        on = out["human_valid"][e][None] & out["present"][e, :n + 1]
        want = _social_want(env, keys[e], out["robot"][e, :n + 1], out["humans"][e, :n + 1, :, :2], on,
                            out["actions"][e, :n], bool(out["success"][e]), bool(out["collided"][e]),
                            out["occupancy"][e])
        _check_social(out["metrics"], e, want)
        seen.add(want["outcome"])
    assert {"success", "collision"} <= seen


def test_social_metrics_recompute_from_random_walks(env):
    """The same on episodes of random actions (stops, turns, time-outs, people walking into the
    robot), read from the simulator's state at the end (``envs.metrics.social_metrics``)."""
    from envs.metrics import social_metrics

    rng = np.random.default_rng(5)
    seen, colliders = set(), set()
    for key in jax.random.split(jax.random.PRNGKey(5), 24):
        acts = rng.choice(4, env.cfg.max_steps, p=[0.006, 0.45, 0.272, 0.272])
        first, tr = stepped(env, key, acts, lambda prev, s: (prev.done, s.pose, s.humans.xy, s.humans.present, s.done))
        sim0 = first.pipeline_state
        done_before, poses, hxy, pres, done = (np.asarray(x) for x in tr)
        n = int(np.argmax(done)) + 1 if done.any() else len(acts)
        # the final state: stepped once more past the end changes nothing
        st = first
        for a in acts[:n]:
            st = jitted(env, "step")(st, jnp.int32(a))
        sim = st.pipeline_state
        social = {"stopped": sim.stopped, **{f: getattr(sim.tally, f) for f in type(sim.tally).__dataclass_fields__}}
        m = social_metrics(env.success(sim)[None], sim.collided[None], sim.t[None], sim.path_m[None],
                           {k: jnp.asarray(v)[None] for k, v in social.items()}, env.cfg)
        r = np.concatenate([np.asarray(sim0.pose)[None], poses[:n]])
        h = np.concatenate([np.asarray(sim0.humans.xy)[None], hxy[:n]])
        on = np.asarray(sim0.ep.human_valid)[None] & np.concatenate([np.asarray(sim0.humans.present)[None], pres[:n]])
        want = _social_want(env, key, r, h, on, acts[:n], bool(env.success(sim)), bool(sim.collided),
                            np.asarray(sim0.ep.heights) > 0)
        _check_social(m, 0, want)
        seen.add(want["outcome"])
        colliders.add(want["collision_by"])
    assert {"collision", "stopped_short"} <= seen and ({"timeout", "stuck"} & seen)
    assert len(colliders) >= 2


def test_path_psc_bumps_and_step_limit_against_a_trace(env):
    """Random actions; every counter of the simulator recomputed from the recorded trace."""

    rng = np.random.default_rng(3)
    eps, acts, traces = [], [], []
    for key in jax.random.split(jax.random.PRNGKey(3), 6):
        a = rng.choice(4, env.cfg.max_steps + 5, p=RANDOM_P)
        first, tr = stepped(env, key, a, lambda prev, s: (prev.done, prev.pose, s.pose, s.humans.xy, s.path_m,
                                                           s.psc_steps, s.bumps, s.blocked, s.t))
        eps.append(first.pipeline_state.ep)
        acts.append(a)
        traces.append(tr)
    eps = stacked(eps)
    tr = (np.stack(acts),) + tuple(stacked(traces))
    a, was_done, p0, p1, hxy, path, psc, bumps, blocked, t = (np.asarray(x) for x in tr)
    valid = np.asarray(eps.human_valid)
    live = ~was_done  # steps taken before the episode ended
    moved = np.linalg.norm(p1[..., :2] - p0[..., :2], axis=-1) * live
    np.testing.assert_allclose(path[:, -1], moved.sum(1), atol=1e-4)  # path length = distance moved
    d = np.linalg.norm(hxy - p1[..., None, :2], axis=-1)
    dmin = np.where(valid[:, None], d, np.inf).min(-1)
    np.testing.assert_array_equal(psc[:, -1], ((dmin >= env.cfg.psc_m) & live).sum(1))
    # blocked: a forward step that moved less than 0.6 of the step; bumps count them
    want_blocked = (a == FORWARD) & (moved < 0.6 * env.cfg.robot.forward_m) & live
    np.testing.assert_array_equal(blocked & live, want_blocked)
    np.testing.assert_array_equal(bumps[:, -1], want_blocked.sum(1))
    assert want_blocked.any() and (~want_blocked & (a == FORWARD) & live).any()
    # step limit: no episode runs past max_steps, and one still running there ends at it
    assert t.max() == env.cfg.max_steps
    assert np.all(t[:, -1] <= env.cfg.max_steps)


def _split_np(x):
    hi = (x.view(np.uint32) & np.uint32(0xFFFFF000)).view(np.float32)
    return hi, (x - hi).astype(np.float32)


def test_norm_and_dot_give_the_unfused_bits_whatever_xla_fuses():
    """geometry.dot2 / norm2 / mul_exact_terms: every product is exact, so XLA's FMAs (which
    product of a0 b0 + a1 b1 it keeps unrounded depends on the compiled loop, and changed
    min_human_m with the slots per device) cannot change a bit: the jitted results equal NumPy's
    unfused float32 evaluation of the same sums, and lie within 1.2 ulp (norm) of the exact
    value. A plain norm (XLA fuses) or a 13-bit split (inexact products) fails the first check."""
    from envs.geometry import dot2, mul_exact_terms, norm2

    rng = np.random.default_rng(3)
    a = rng.uniform(-20, 20, (20000, 2)).astype(np.float32)
    b = rng.uniform(-20, 20, (20000, 2)).astype(np.float32)

    def prod_np(x, y):
        xh, xl = _split_np(x)
        yh, yl = _split_np(y)
        return np.float32(xh * yh) + ((np.float32(xh * yl) + np.float32(xl * yh)) + np.float32(xl * yl))

    want_dot = prod_np(a[:, 0], b[:, 0]) + prod_np(a[:, 1], b[:, 1])  # each term as dot2 sums it
    got_dot = np.asarray(jax.jit(dot2)(a, b))
    np.testing.assert_array_equal(got_dot.view(np.uint32), want_dot.astype(np.float32).view(np.uint32))
    np.testing.assert_array_equal(np.asarray(jax.jit(mul_exact_terms)(a, b)).view(np.uint32),
                                  prod_np(a, b).astype(np.float32).view(np.uint32))
    got = np.asarray(jax.jit(norm2)(a)).astype(np.float64)
    exact = np.sqrt((a.astype(np.float64) ** 2).sum(-1))
    assert np.max(np.abs(got - exact) / np.spacing(exact.astype(np.float32))) <= 1.2
    assert float(norm2(jnp.array([3.0, -4.0]))) == 5.0 and float(norm2(jnp.zeros(2))) == 0.0
