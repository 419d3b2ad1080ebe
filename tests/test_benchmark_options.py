"""The released benchmark's rules as options (``--env``): the robot's long collision footprint,
geodesic distances for PSC and success, humans repelled by humans, the benchmark's A*; each on
hand-built cases against closed forms or a NumPy transcription of the rule."""

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

import jax.numpy as jnp

from envs import humans as hm
from envs.baselines.astar import astar
from envs.config import EnvConfig, HumanConfig, RobotConfig, apply_overrides
from envs.env import FORWARD, LEFT, RIGHT, SocialNavEnv
from envs.geometry import clearance

RES = 0.05


def _people(xy):
    xy = jnp.asarray(xy, jnp.float32)
    n = xy.shape[0]
    return NS(xy=xy, present=jnp.ones(n, bool)), NS(human_valid=jnp.ones(n, bool))


@pytest.mark.parametrize("length,want", [(0.0, [0.5, 0.5, 0.8]), (1.1, [0.2, 0.5, 0.5])])
def test_collision_footprint_disk_or_capsule(length, want):
    env = SocialNavEnv(EnvConfig(robot=RobotConfig(body_length_m=length)))
    pose = jnp.array([3.0, 3.0, math.pi / 2])  # facing +y
    for (dx, dy), w in zip([(0.0, 0.5), (0.5, 0.0), (0.0, -0.8)], want):  # ahead, beside, behind
        hs, ep = _people([[3.0 + dx, 3.0 + dy]])
        assert float(env.body_gap(pose, hs, ep)) == pytest.approx(w, abs=1e-5)


def _walled(wall_cols, rows):
    heights = np.zeros((120, 120), np.float32)
    heights[rows[0]:rows[1], wall_cols] = 2.5
    return NS(heights=jnp.asarray(heights))


def test_geodesic_distances_go_around_walls_and_equal_the_line_in_sight():
    env = SocialNavEnv(EnvConfig(geodesic_metrics=True))
    flat = SocialNavEnv(EnvConfig())
    ep = _walled(48, (20, 60))  # a wall at x = 2.4 m from y = 1.0 to 3.0 m
    xy = jnp.array([2.0, 2.0])
    targets = jnp.array([[2.8, 2.0], [2.0, 2.9], [1.3, 1.6]])  # behind the wall; in sight; in sight
    d = np.asarray(env.near_distances(ep, xy, targets, 1.5))
    line = np.linalg.norm(np.asarray(targets) - np.asarray(xy), axis=1)
    np.testing.assert_allclose(d[1:], line[1:], rtol=1e-6)
    around = 2 * math.hypot(0.4, 1.0 + RES)  # over the wall's end at y = 3.0 m and back
    assert around - 0.05 <= d[0] <= around + 0.15
    np.testing.assert_allclose(np.asarray(flat.near_distances(ep, xy, targets, 1.5)), line, rtol=1e-6)
    # beyond the patch, or sealed off: infinitely far
    sealed = _walled(48, (0, 120))
    assert np.isinf(np.asarray(env.near_distances(sealed, xy, targets[:1], 1.5))[0])


def _repel_numpy(xy, heading, prop, walk, valid):
    """The rule as stated, one human at a time (no walls in reach)."""
    out = xy.copy()
    for i in range(len(xy)):
        if not walk[i]:
            continue
        m = prop[i] - xy[i]
        v = np.linalg.norm(m)
        want = m.copy()
        f = np.array([math.cos(heading[i]), math.sin(heading[i])])
        for j in range(len(xy)):
            r = xy[j] - xy[i]
            d = np.linalg.norm(r)
            if j == i or not valid[j] or d >= 2.0 or d == 0 or r @ f / d <= 0.5:
                continue
            want -= 8.0 * v * math.exp(-d * d / 8.0) * r / d
        out[i] = xy[i] + want / np.linalg.norm(want) * v
    return out


def test_the_push_decay_is_exp_from_multiply_adds_only():
    """The push's exp(-d^2/8) for d < 2 m: within 2 ulp of exp, computed without XLA's exp (on
    XLA:CPU that rounds differently with the vector width in some programs: arrays of 3, 5 or 7
    elements against 1, 2, 4 or 8; results must not change with the slots per device)."""
    import jax

    d = np.linspace(0.0, 2.0, 40001, dtype=np.float32)
    got = np.asarray(jax.jit(hm.push_decay)(d))
    true = np.exp(-d.astype(np.float64) ** 2 / 8.0)
    assert np.max(np.abs(got - true) / np.spacing(true.astype(np.float32))) <= 2.0
    prims = {e.primitive.name for e in jax.make_jaxpr(hm.push_decay)(d).jaxpr.eqns}
    assert prims <= {"mul", "add", "div", "neg", "clamp", "max", "min", "pjit", "jit", "broadcast_in_dim",
                     "convert_element_type", "sub"}, prims
    assert float(hm.exp_small(np.float32(-3.0))) == float(hm.exp_small(np.float32(-0.5)))  # clipped


def test_repelled_humans_step_aside_at_their_speed_as_the_rule_says():
    rng = np.random.default_rng(0)
    n = 5
    xy = rng.uniform(2.0, 4.0, (n, 2)).astype(np.float32)
    heading = rng.uniform(-math.pi, math.pi, n).astype(np.float32)
    step = rng.uniform(0.05, 0.1, n).astype(np.float32)
    prop = xy + step[:, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    walk = np.array([True, True, True, False, True])
    valid = np.array([True, True, True, True, False])
    occ = np.zeros((140, 140), bool)
    occ[0] = occ[-1] = occ[:, 0] = occ[:, -1] = True
    ep = NS(clear_m=clearance(jnp.asarray(occ), RES))
    hs = NS(xy=jnp.asarray(xy), heading=jnp.asarray(heading))
    got, blocked = hm.repel_step(hs, ep, jnp.asarray(prop), jnp.asarray(walk), jnp.asarray(valid), HumanConfig(), RES)
    want = _repel_numpy(xy, heading, prop, walk, valid)
    np.testing.assert_allclose(np.asarray(got), want, atol=1e-5)
    assert not np.asarray(blocked).any()
    np.testing.assert_allclose(np.linalg.norm(np.asarray(got) - xy, axis=1)[walk], step[walk], rtol=1e-4)
    # head-on, 1.5 m apart: each steps aside instead of stopping (the blocking rule stops them)
    xy2 = np.array([[2.0, 3.0], [3.5, 3.0]], np.float32)
    hd2 = np.array([0.0, math.pi], np.float32)
    prop2 = xy2 + np.array([[0.08, 0.0], [-0.08, 0.0]], np.float32)
    hs2 = NS(xy=jnp.asarray(xy2), heading=jnp.asarray(hd2))
    got2, _ = hm.repel_step(hs2, ep, jnp.asarray(prop2), jnp.ones(2, bool), jnp.ones(2, bool), HumanConfig(), RES)
    got2 = np.asarray(got2)
    assert np.all(np.abs(got2[:, 1] - 3.0) < 1e-6)  # exactly head-on: pushed straight back, not aside
    assert got2[0, 0] < 2.0 and got2[1, 0] > 3.5  # the push (8 v e^{-0.28}) outweighs the path: they back off


def _astar_case(last, alt, heading):
    """A* on an open 4 m floor, goal 2 m along +x; the robot at (1, 2) facing ``heading``."""
    H = W = 80
    yy, xx = np.mgrid[:H, :W]
    field = jnp.asarray(np.hypot(xx - 60, yy - 40).astype(np.float32))
    sim = NS(ep=NS(goal_field=field))
    obs = {"pose": jnp.array([1.0, 2.0, heading]), "goal": jnp.array([3.0, 2.0]), "blocked": jnp.bool_(False)}
    st = {"field": field, "last": jnp.int32(last), "alt": jnp.int32(alt)}
    return st, obs, sim


@pytest.mark.parametrize("forced", [False, True])
def test_astar_forced_forward_after_three_alternating_turns(forced):
    pol = astar(RES, turn_deg=15.0, forced_forward=forced)
    st, obs, sim = _astar_case(RIGHT, 3, 1.0)  # 57 degrees off the path: a turn is due
    st2, a = pol.act(None, st, obs, sim)
    assert int(a) == (FORWARD if forced else RIGHT)
    assert int(st2["alt"]) == (0 if forced else 1)  # RIGHT after RIGHT does not alternate
    st, obs, sim = _astar_case(LEFT, 2, 1.0)
    st2, a = pol.act(None, st, obs, sim)
    assert int(a) == RIGHT and int(st2["alt"]) == 3  # the third alternating turn
    st, obs, sim = _astar_case(LEFT, 2, 0.2)  # 11.5 degrees: within 15, forward
    assert int(pol.act(None, st, obs, sim)[1]) == FORWARD
    tight = astar(RES, turn_deg=4.77, forced_forward=forced)  # one turn step of the falcon robot
    assert int(tight.act(None, st, obs, sim)[1]) == RIGHT


def test_env_overrides_parse_types_and_refuse_by_name():
    cfg = apply_overrides(EnvConfig(), ["humans.avoidance=repel", "robot.body_length_m=1.1", "geodesic_metrics=true",
                                        "astar_tolerance_deg=15", "astar_forced_forward=1"])
    assert (cfg.humans.avoidance, cfg.robot.body_length_m, cfg.geodesic_metrics) == ("repel", 1.1, True)
    assert cfg.astar_tolerance_deg == 15.0 and cfg.astar_forced_forward is True
    for bad, msg in [("humans.avoidance=walk", "humans.avoidance must be one of"),
                     ("robot.body_length_m=0.3", r"robot.body_length_m must be in \[0.5, 3.0\]"),
                     ("geodesic_metrics=maybe", "env field geodesic_metrics must be true or false; got 'maybe'"),
                     ("robot.wheels=4", "unknown env field 'robot.wheels'"),
                     ("astar_tolerance_deg=120", "astar_tolerance_deg must be in"),
                     ("max_steps", "expects FIELD=VALUE")]:
        with pytest.raises(ValueError, match=msg):
            apply_overrides(EnvConfig(), [bad])


@pytest.mark.slow  # three reset programs (about 25 s each to compile)
def test_start_in_footprint_puts_human_0_inside_and_the_first_step_counts_it():
    """The released benchmark's ~7% of episodes that start with a person inside the robot's
    footprint: with probability 1 human 0 starts within 0.2 m of the robot and the first step is
    a collision whatever the robot does; the other humans and the robot's start are the draws of
    the option switched off; with probability 0.5 about half the episodes do it."""
    import dataclasses

    import jax

    from envs.config import SceneConfig

    base = EnvConfig(scene=SceneConfig(size_m=6.4, geodesic_min_m=1.5, geodesic_max_m=6.0, furniture=4),
                     humans=HumanConfig(max_humans=3, min_humans=3))
    cfgs = [dataclasses.replace(base, humans=dataclasses.replace(base.humans, start_in_footprint=p))
            for p in (0.0, 1.0, 0.5)]
    keys = jax.random.split(jax.random.PRNGKey(3), 24)
    sims = []
    for cfg in cfgs:
        env = SocialNavEnv(cfg)
        st = jax.jit(jax.vmap(env.reset))(keys)
        sims.append((env, st))
    off, on, half = (s.pipeline_state for _, s in sims)
    gap = lambda sim: np.linalg.norm(np.asarray(sim.humans.xy[:, 0]) - np.asarray(sim.pose[:, :2]), axis=-1)
    assert np.all(gap(on) <= 0.2 + 1e-6) and np.all(gap(off) > 2.0)
    np.testing.assert_array_equal(np.asarray(on.pose), np.asarray(off.pose))
    np.testing.assert_array_equal(np.asarray(on.humans.xy[:, 1:]), np.asarray(off.humans.xy[:, 1:]))
    env_on, st_on = sims[1]
    step = jax.jit(jax.vmap(env_on.step))
    for a in (FORWARD, LEFT, 0):
        assert np.all(np.asarray(step(st_on, jnp.full(24, a, jnp.int32)).pipeline_state.collided))
    inside = gap(half) <= 0.2 + 1e-6
    assert 4 <= inside.sum() <= 20  # Binomial(24, 0.5): outside this range p < 0.002
    np.testing.assert_array_equal(np.asarray(half.humans.xy[~inside, 0]), np.asarray(off.humans.xy[~inside, 0]))
