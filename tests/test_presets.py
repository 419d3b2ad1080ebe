"""Benchmark presets: kinematics from their sources, humans as the source walks them, episode
redraws, the policy's map holding the scene, and the episode pool's determinism."""

import dataclasses
import math

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from envs.config import PRESETS, CameraConfig, SceneConfig, preset
from envs.env import FORWARD, LEFT, RIGHT, SocialNavEnv
from envs.humans import HumanState, step_humans
from envs.rollout import run_episodes
from sncore.config import PolicyConfig
from sncore.coords import world_to_map
from sncore.eikonal import distance_field
from tests.programs import jitted

SOURCES = {  # (robot forward m, robot turn deg, human base step m) from the published configs
    "socialnav_map": (0.208, 14.3, 0.0833),
    "falcon": (0.208, 4.77, 0.0833),
    "falcon2024": (0.0833, 4.77, 0.0833),
    "fast_crowd": (0.25, 15.0, 0.25),
    "socialnav_map_blocking": (0.208, 14.3, 0.0833),
    "falcon_blocking": (0.208, 4.77, 0.0833),
}
KINEMATICS = sorted(n for n in SOURCES if not n.endswith("_blocking"))  # a _blocking preset moves as its sibling
SMALL_SCENE = SceneConfig(size_m=6.4, geodesic_min_m=1.5, geodesic_max_m=6.0, furniture=3)
CAM = CameraConfig(width=16, height=12)


def small(name, **humans):
    cfg = preset(name)
    return dataclasses.replace(cfg, scene=SMALL_SCENE, camera=CAM, max_steps=300,
                               humans=dataclasses.replace(cfg.humans, **humans))


def test_unknown_preset_is_refused_with_the_names():
    with pytest.raises(ValueError, match="^preset must be one of .*falcon2024.*socialnav_map"):
        preset("habitat")
    assert sorted(PRESETS) == sorted(SOURCES)
    from experiments.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices["evaluate"]
    text = next(a.help for a in sub._actions if "--preset" in a.option_strings)
    assert all(name in text.replace(",", " ").split() for name in PRESETS), text


def test_presets_follow_the_released_rules_or_keep_snmaps_by_name():
    """socialnav_map and falcon on the released benchmark's rules (shared notes: the 1.1 m body,
    geodesic distances, A* within 15 degrees and forced forward, 7% of starts inside the
    footprint, humans pushed by humans); each ``_blocking`` twin is its sibling on snmap's own
    rules, which are the configs' defaults; the other presets keep snmap's rules."""
    rules = {"robot.body_length_m": (1.1, 0.0), "humans.avoidance": ("repel", "block"),
             "humans.start_in_footprint": (0.07, 0.0), "geodesic_metrics": (True, False),
             "astar_tolerance_deg": (15.0, 0.0), "astar_forced_forward": (True, False)}

    def get(cfg, name):
        *group, leaf = name.split(".")
        return getattr(getattr(cfg, group[0]) if group else cfg, leaf)

    for name in PRESETS:
        cfg = preset(name)
        released = name in ("socialnav_map", "falcon")
        for field, (rel, own) in rules.items():
            assert get(cfg, field) == (rel if released else own), (name, field)
    for name in ("socialnav_map", "falcon"):
        twin, cfg = preset(name + "_blocking"), preset(name)
        strip = dict(robot=dataclasses.replace(cfg.robot, body_length_m=0.0),
                     humans=dataclasses.replace(cfg.humans, start_in_footprint=0.0, avoidance="block",
                                                area_per_human_m2=35.0),  # calibrated per rule set
                     geodesic_metrics=False, astar_tolerance_deg=0.0, astar_forced_forward=False)
        assert dataclasses.replace(cfg, **strip) == twin


@pytest.mark.parametrize("name", KINEMATICS)
def test_robot_step_and_turn_match_the_source(name):
    fwd, turn, hstep = SOURCES[name]
    cfg = small(name, fixed_count=0, min_humans=0, max_humans=1)
    assert math.isclose(cfg.humans.step_m, hstep)
    env = SocialNavEnv(cfg, heights=np.zeros((128, 128), np.float32))
    # the preset's step on a state of the shared empty floor (same shapes; no humans, the pose set)
    sim = _empty_floor_state(1, fixed_count=0, min_humans=0)
    sim = sim.replace(pose=jnp.array([3.2, 3.2, 0.3], jnp.float32))
    step = jitted(env, "sim_step")
    moved = step(sim, jnp.int32(FORWARD))
    np.testing.assert_allclose(np.asarray(moved.pose[:2]) - [3.2, 3.2], fwd * np.array([math.cos(0.3), math.sin(0.3)]),
                               atol=1e-5)
    assert float(moved.path_m) == pytest.approx(fwd, abs=1e-5)
    left = step(sim, jnp.int32(LEFT))
    right = step(sim, jnp.int32(RIGHT))
    assert math.degrees(float(left.pose[2]) - 0.3) == pytest.approx(turn, abs=1e-3)
    assert math.degrees(0.3 - float(right.pose[2])) == pytest.approx(turn, abs=1e-3)
    # the policy and A* get the turn from the environment
    assert PolicyConfig.for_env(cfg).robot_turn_deg == turn
    assert PolicyConfig.for_env(cfg).give_up_steps == math.ceil(360 / turn)


def _empty_floor_state(max_humans: int, **humans):
    """A reset state of the small scene on an empty 128 x 128 floor (socialnav_map's preset with
    ``max_humans``): one compiled reset shared by the tests that replace what they test (the
    pose, the humans), since every preset's state has the same shapes and, on this floor, the same
    walls (none) and clearance."""
    env = SocialNavEnv(small("socialnav_map", max_humans=max_humans, **humans), heights=np.zeros((128, 128), np.float32))
    return jitted(env, "reset")(jax.random.PRNGKey(1)).pipeline_state


def _walkers(env, routes, heading, speed=0.09):
    """An episode whose humans i walk routes[i] = (start, goal) (m), the others off, for ``env`` on
    the empty 128 x 128 floor of the small scene (the humans' step reads the episode's clearance and
    its humans only: the rest of the episode is the shared empty floor's)."""
    assert env.replay is None and env.cfg.scene == SMALL_SCENE
    assert env.fixed_heights is not None and env.fixed_heights.shape == (128, 128) and not np.any(env.fixed_heights)
    ep = _empty_floor_state(env.cfg.humans.max_humans).ep
    cell = env.route_factor * env.res
    h, w = ep.human_fields.shape[-2:]
    free = np.ones((h, w), bool)
    N = ep.human_valid.shape[0]
    wp = np.zeros((N, 3, 2), np.float32)
    flds = np.zeros(ep.human_fields.shape, np.float32)
    for i, (start, goal) in enumerate(routes):
        wp[i] = [start, goal, goal]
        for j, p in enumerate((start, goal, goal)):
            src = np.zeros((h, w), bool)
            src[int(round(p[1] / cell)), int(round(p[0] / cell))] = True
            flds[i, j] = np.asarray(distance_field(jnp.asarray(free), jnp.asarray(src)))
    ep = ep.replace(human_valid=jnp.arange(N) < len(routes), human_wp=jnp.asarray(wp),
                    human_fields=jnp.asarray(flds), human_speed=jnp.full((N,), speed, jnp.float32))
    d = wp[:, 1] - wp[:, 0]
    hd = np.where(np.isnan(heading), np.arctan2(d[:, 1], d[:, 0]), heading).astype(np.float32)
    hs = HumanState(xy=jnp.asarray(wp[:, 0]), heading=jnp.asarray(hd),
                    target=jnp.ones(N, jnp.int32), stand=jnp.zeros(N, jnp.int32),
                    waited=jnp.zeros(N, jnp.int32), finished=jnp.zeros(N, bool),
                    present=ep.human_valid)
    return ep, hs


def _one_walker(env, start, goal, heading):
    return _walkers(env, [(start, goal)], heading)


def test_two_humans_walking_head_on_never_overlap():
    # fast_crowd's 0.25 m steps, 1.1 m apart, walking toward each other. The first moves (0.85 m
    # to the other: nobody within 0.8 m ahead, so the "ahead" rule does not act); the second, 0.85 m
    # from the first's new position (not ahead either), would end 0.6 m from it: only the rule that
    # checks each move against the positions already decided this step (2 r + 5 cm) stops it.
    # Checked against the old positions it would move (0.85 m from the first's old position).
    env = SocialNavEnv(small("fast_crowd"), heights=np.zeros((128, 128), np.float32))
    ep, hs = _walkers(env, [((2.0, 3.2), (5.0, 3.2)), ((3.1, 3.2), (0.5, 3.2))], np.nan, speed=0.25)
    step = jax.jit(lambda k, hs: step_humans(k, hs, ep, jnp.zeros(2), env.cfg, env.res, env.route_factor))
    gaps = []
    for i in range(30):
        hs = step(jax.random.PRNGKey(i), hs)
        gaps.append(float(jnp.linalg.norm(hs.xy[0] - hs.xy[1])))
    assert min(gaps) >= 2 * env.cfg.humans.radius_m + 0.05 - 1e-5, min(gaps)
    assert gaps[0] == pytest.approx(0.85, abs=1e-4)  # the first moved, the second waited


def test_human_turns_in_place_then_walks_at_its_speed_then_stands():
    env = SocialNavEnv(small("socialnav_map"), heights=np.zeros((128, 128), np.float32))
    # facing away from its path (pi/2 off): it must turn at 4.77 deg/step before walking
    ep, hs = _one_walker(env, (1.0, 3.2), (5.0, 3.2), math.pi / 2)
    step = jax.jit(lambda k, hs: step_humans(k, hs, ep, jnp.zeros(2), env.cfg, env.res, env.route_factor))
    xs, hd, fin = [], [], []
    for i in range(120):
        hs = step(jax.random.PRNGKey(i), hs)
        xs.append(np.asarray(hs.xy[0]))
        hd.append(float(hs.heading[0]))
        fin.append(bool(hs.finished[0]))
    xs = np.array(xs)
    moves = np.linalg.norm(np.diff(np.vstack([[1.0, 3.2], xs]), axis=0), axis=1)
    n_turn = math.ceil((math.pi / 2 - 0.1) / math.radians(4.77))
    assert np.all(moves[:n_turn] < 1e-6), moves[:n_turn + 2]  # turning in place
    assert hd[0] == pytest.approx(math.pi / 2 - math.radians(4.77), abs=1e-5)
    walking = moves[(moves > 1e-6)]
    assert abs(walking[:-1].mean() - 0.09) <= 0.05 * 0.09  # mean step within 5% of its speed
    assert fin[-1]
    first = fin.index(True)
    assert np.abs(xs[first:] - xs[first]).max() == 0.0  # after the last waypoint it never moves
    assert np.linalg.norm(xs[first] - [5.0, 3.2]) < 0.15


@pytest.fixture(scope="module")
def crowded_rollouts():
    """8 episodes x 300 steps with many humans, random robot actions, on snmap's blocking rule (under
    the released push bodies may overlap: README, Presets)."""
    env = SocialNavEnv(small("socialnav_map_blocking", max_humans=6, min_humans=6, area_per_human_m2=4.0))

    def one(key):
        k0, k1 = jax.random.split(key)
        st = env.reset(k0)

        def body(st, k):
            a = jax.random.choice(k, 4, p=jnp.array([0.0, 0.4, 0.3, 0.3]))
            st = env.step(st, a)
            s = st.pipeline_state
            return st, (s.humans.xy, s.humans.finished, s.done)

        _, tr = jax.lax.scan(body, st, jax.random.split(k1, 300))
        return st.pipeline_state.ep.human_valid, tr

    valid, (xy, fin, done) = jax.jit(jax.vmap(one))(jax.random.split(jax.random.PRNGKey(5), 8))
    return env, np.asarray(valid), np.asarray(xy), np.asarray(fin), np.asarray(done)


def test_no_two_humans_ever_overlap(crowded_rollouts):
    env, valid, xy, _, done = crowded_rollouts
    r = env.cfg.humans.radius_m
    worst = np.inf
    for e in range(xy.shape[0]):
        p = xy[e][:, valid[e]]  # [T, n, 2]
        d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
        n = p.shape[1]
        d[:, np.arange(n), np.arange(n)] = np.inf
        worst = min(worst, d.min())
    assert valid.sum() >= 8 * 5
    assert worst >= 2 * r - 1e-5, worst


def test_humans_stand_still_after_their_last_waypoint(crowded_rollouts):
    _, valid, xy, fin, _ = crowded_rollouts
    n_fin = 0
    for e in range(xy.shape[0]):
        for i in np.nonzero(valid[e])[0]:
            if fin[e, :, i].any():
                t = int(np.argmax(fin[e, :, i]))
                assert np.abs(xy[e, t:, i] - xy[e, t, i]).max() == 0.0
                n_fin += 1
    assert n_fin >= 5  # the check ran on humans that finished their route


def test_failed_episodes_are_redrawn_and_valid():
    # a geodesic range that the 6.4 m scene often cannot offer: sampling fails now and then
    cfg = dataclasses.replace(small("socialnav_map"), max_steps=2,
                              scene=dataclasses.replace(SMALL_SCENE, geodesic_min_m=7.5, geodesic_max_m=8.0))
    env = SocialNavEnv(cfg)
    keys = jax.random.split(jax.random.PRNGKey(3), 16)
    first_ok = np.asarray(jax.jit(jax.vmap(lambda k: env.reset(k).pipeline_state.ep.ok))(keys))
    from envs.baselines.astar import astar

    out = run_episodes(env, astar(env.res), keys, slots=4)
    assert (~first_ok).sum() >= 2  # the case is exercised
    np.testing.assert_array_equal(out["redraws"] > 0, ~first_ok)
    assert out["ok"].all()
    g = out["geodesic_m"]
    assert np.all((g >= 7.5 - 1e-4) & (g <= 8.0 + 1e-4)), g


def test_buildings_episodes_fit_the_policy_map():
    cfg = preset("socialnav_map", scenario="buildings")
    env = SocialNavEnv(dataclasses.replace(cfg, camera=CAM))
    pc = PolicyConfig.for_env(env.cfg)
    S = env.cfg.scene.size_m
    corners = jnp.array([[0.0, 0.0], [S, 0.0], [0.0, S], [S, S]])
    starts, goals = jax.jit(jax.vmap(lambda k: (lambda e: (e.start, e.goal))(env.reset(k).pipeline_state.ep)))(
        jax.random.split(jax.random.PRNGKey(0), 24))
    for s, g in zip(np.asarray(starts), np.asarray(goals)):
        pts = np.asarray(world_to_map(jnp.vstack([corners, g[None]]), jnp.asarray(s), pc))
        # every point of the scene (so every robot position) and the goal lie in the map, with
        # room for the planning window
        assert pts.min() >= 0 and pts.max() <= pc.map_cells - 1, (s, pts)
    assert pc.map_cells >= 2 * math.sqrt(2) * S / env.res


@pytest.fixture(scope="module")
def pool_env():
    return SocialNavEnv(dataclasses.replace(small("socialnav_map", max_humans=3, min_humans=2,
                                                  area_per_human_m2=8.0), max_steps=60))


@pytest.fixture(scope="module")
def pool_astar(pool_env):  # one policy object: the tests below share its compiled pool programs
    from envs.baselines.astar import astar

    env = pool_env
    return astar(env.res, env.cfg.robot.radius_m, env.cfg.success_m, env.cfg.robot.turn_deg)


def test_pool_results_do_not_depend_on_slots_or_devices(pool_env, pool_astar):
    env, pol = pool_env, pool_astar
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(7), i))(np.arange(10))
    # every episode in its own slot on one device, against two slots on each of two devices that
    # refill (the layout the tests below share): slots, devices and refills all differ
    runs = [run_episodes(env, pol, keys, slots=s, devices=d, record=True) for s, d in [(10, 1), (3, 2)]]
    ref = runs[0]
    assert ref["steps"].min() < ref["steps"].max()  # episodes end at different steps
    for r in runs[1:]:
        for k in ("steps", "path_m", "success", "collided", "min_human_m", "robot", "humans", "actions"):
            np.testing.assert_array_equal(r[k], ref[k], err_msg=k)
    # and each equals a plain stepping of that episode alone
    st = jitted(env, "reset")(keys[4])
    step = jitted(env, "step")
    init = jax.jit(lambda s: pol.init(None, s.obs, s.pipeline_state))
    act = jax.jit(lambda f, s: pol.act(None, f, s.obs, s.pipeline_state))
    f = init(st)
    poses = [np.asarray(st.pipeline_state.pose)]
    while not bool(st.pipeline_state.done):
        f, a = act(f, st)
        st = step(st, a)
        poses.append(np.asarray(st.pipeline_state.pose))
    n = int(st.pipeline_state.t)
    assert n == ref["steps"][4]
    np.testing.assert_array_equal(np.array(poses), ref["robot"][4, :n + 1])


def test_a_blocked_human_gives_up_its_waypoint_after_ten_waits():
    """A human standing 0.6 m ahead on the route: the walker waits (no move) and, after more than 10
    blocked steps, heads for its next waypoint instead."""
    env = SocialNavEnv(small("fast_crowd"), heights=np.zeros((128, 128), np.float32))
    ep, hs = _walkers(env, [((1.0, 3.2), (5.0, 3.2)), ((1.6, 3.2), (1.6, 3.2))], np.nan, speed=0.25)
    step = jax.jit(lambda k, hs: step_humans(k, hs, ep, jnp.full(2, -10.0), env.cfg, env.res, env.route_factor))
    targets, xs = [], []
    for i in range(13):
        hs = step(jax.random.PRNGKey(i), hs)
        targets.append(int(hs.target[0]))
        xs.append(float(hs.xy[0, 0]))
    assert xs[:10] == [1.0] * 10  # waiting behind the standing human
    assert targets[:10] == [1] * 10 and targets[11] == 2  # gave up waypoint 1 after the 11th wait


@pytest.mark.parametrize("react,rule", [(False, "block"), (True, "block"), (True, "repel")])
def test_reacting_humans_wait_for_the_robot_close_ahead(react, rule):
    """Under either human-human rule (the released push, or blocking)."""
    cfg = small("socialnav_map")
    cfg = dataclasses.replace(cfg, humans=dataclasses.replace(cfg.humans, react_to_robot=react, avoidance=rule))
    env = SocialNavEnv(cfg, heights=np.zeros((128, 128), np.float32))
    ep, hs = _walkers(env, [((1.2, 3.2), (5.0, 3.2))], np.nan, speed=0.09)
    robot = jnp.array([2.0, 3.2])  # 0.8 m ahead of the human, on its path
    hs2 = jax.jit(lambda k, hs: step_humans(k, hs, ep, robot, env.cfg, env.res, env.route_factor))(jax.random.PRNGKey(0), hs)
    moved = float(jnp.linalg.norm(hs2.xy[0] - hs.xy[0]))
    assert (moved < 1e-6) if react else (moved > 0.05)
    # behind the human (not ahead): a reacting human walks on
    behind = jnp.array([0.4, 3.2])
    hs3 = jax.jit(lambda k, hs: step_humans(k, hs, ep, behind, env.cfg, env.res, env.route_factor))(jax.random.PRNGKey(0), hs)
    assert float(jnp.linalg.norm(hs3.xy[0] - hs.xy[0])) > 0.05


def test_episode_counts_share_one_program_and_keep_their_results(pool_env, pool_astar):
    """Each device's episodes sit in a power-of-two buffer: 4 and 7 episodes on 3 slots (2 per
    device) run one compiled program, and episode i's result is the same in either run."""
    from envs import rollout

    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(7), i))(np.arange(7))
    a = run_episodes(pool_env, pool_astar, keys[:4], slots=3, record=True)
    b = run_episodes(pool_env, pool_astar, keys, slots=3, record=True)
    _, segment = rollout._programs(pool_env, pool_astar, True, 2, 2)
    assert segment._cache_size() == 1
    assert [rollout._bucket(n) for n in (1, 2, 8, 9, 500)] == [8, 8, 8, 16, 512]
    for k in ("steps", "path_m", "success", "min_human_m", "robot", "actions"):
        np.testing.assert_array_equal(a[k], b[k][:4], err_msg=k)
    assert a["steps"].shape == (4,) and b["robot"].shape[0] == 7


@pytest.mark.parametrize("bug", ["loses finished episodes", "never ends an episode"])
def test_a_broken_pool_fails_instead_of_spinning(pool_env, pool_astar, monkeypatch, bug):
    from envs import rollout

    env, pol = pool_env, pool_astar
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(7), i))(np.arange(10))  # as above: one program
    real = rollout.compiled_programs

    def broken(*a):  # the finished count never rises, or the loop steps on past any episode's end
        init, segment = real(*a)
        if bug == "loses finished episodes":
            return init, lambda c, *b: (lambda n: n.replace(done=n.done * 0))(segment(c, *b))
        return init, lambda c, *b: (lambda n: n.replace(t=n.t + 10_000))(segment(c, *b))

    monkeypatch.setattr(rollout, "compiled_programs", broken)
    with pytest.raises(RuntimeError, match="stalled: 10 of 10" if bug[0] == "l" else "episode pool stalled"):
        run_episodes(env, pol, keys, slots=3, devices=2, record=True)
