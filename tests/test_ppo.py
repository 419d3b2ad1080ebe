"""The PPO baseline: its observation, reward, saved params and policy, against hand-built cases
and an independent NumPy forward pass."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.baselines import ppo
from experiments.train_ppo import save_params
from envs.config import EnvConfig, HumanConfig, SceneConfig
from envs.env import FORWARD, LEFT, STOP, SocialNavEnv
from envs.raycast import camera_rays
from tests.programs import jitted

ROOM = 128  # cells: a 6.4 m empty room with boundary walls


def _room():
    h = np.zeros((ROOM, ROOM), np.float32)
    h[0, :] = h[-1, :] = h[:, 0] = h[:, -1] = 2.5
    return h


@pytest.fixture(scope="module")
def room_env():
    cfg = EnvConfig(scene=SceneConfig(size_m=ROOM * 0.05, geodesic_min_m=2.0, geodesic_max_m=4.0),
                    humans=HumanConfig(fixed_count=3, min_humans=0, max_humans=3, step_m=0.0))
    return SocialNavEnv(cfg, heights=_room())


@pytest.fixture(scope="module")
def room_state(room_env):
    st = jitted(room_env, "reset")(jax.random.PRNGKey(3))
    assert bool(st.pipeline_state.ep.ok)
    return st.pipeline_state


def _far_humans(sim):
    """Park the humans in a corner, out of sight and out of reach."""
    hs = sim.humans.replace(xy=jnp.full_like(sim.humans.xy, 0.4))
    return sim.replace(humans=hs)


def test_features_goal_and_depth(room_env, room_state):
    """A wall perpendicular to the optical axis has the same z-depth in every pixel that sees it;
    the goal block is (distance / 10, cos, sin) of its bearing in the robot frame."""
    pc = ppo.PPOConfig()
    pose = jnp.array([2.0, 3.2, 0.0], jnp.float32)
    sim = _far_humans(room_state).replace(pose=pose)
    sim = sim.replace(ep=sim.ep.replace(goal=jnp.array([5.0, 7.2], jnp.float32)))
    x = np.asarray(jax.jit(lambda s: ppo.features(pc, room_env, s, s.ep.human_valid))(sim))
    assert x.shape == (pc.obs_size,) == (pc.depth_w * pc.depth_h + 4,)
    depth = x[: pc.depth_w * pc.depth_h].reshape(pc.depth_h, pc.depth_w)
    face = (ROOM - 1) * 0.05 - 0.025  # the inner face of the boundary cells (x and y)
    alpha = camera_rays(pc.camera(room_env.cfg.camera))[0]  # azimuth of each column, left positive
    # a horizontal ray meets the far wall (x = face) unless a side wall (y = face or 0.025) comes first
    side = np.where(alpha > 0, face - 3.2, 3.2 - 0.025)
    fwd = np.minimum(face - 2.0, side / np.maximum(np.abs(np.tan(alpha)), 1e-9))  # z-depth = forward distance
    mid = pc.depth_h // 2  # horizontal rays: no floor before the wall
    assert np.sum(fwd == face - 2.0) >= 10
    np.testing.assert_allclose(depth[mid], fwd / room_env.cfg.camera.max_depth_m, atol=0.06 / 5.0)
    b = math.atan2(4.0, 3.0)
    np.testing.assert_allclose(x[-4:], [0.5, math.cos(b), math.sin(b), 0.0], atol=1e-5)
    # turned by 0.5 rad, the bearing in the robot frame drops by 0.5
    x2 = np.asarray(ppo.features(pc, room_env, sim.replace(pose=pose.at[2].set(0.5)), sim.ep.human_valid))
    np.testing.assert_allclose(x2[-3:-1], [math.cos(b - 0.5), math.sin(b - 0.5)], atol=1e-5)


def test_features_nearest_humans(room_env, room_state):
    """ppo_proximity: the n_near nearest observed humans in the robot frame (forward, left) / 5 m,
    nearest first, with a presence flag; unobserved slots are zeros."""
    pc = ppo.PPOConfig(proximity=True, n_near=3)
    th = 0.7
    pose = jnp.array([3.0, 3.0, th], jnp.float32)
    xy = np.array([[4.0, 3.0], [3.0, 5.5], [2.5, 2.8]], np.float32)
    sim = room_state.replace(pose=pose, humans=room_state.humans.replace(xy=jnp.asarray(xy)))
    valid = jnp.array([True, True, False])
    x = np.asarray(ppo.features(pc, room_env, sim, valid))
    near = x[-9:].reshape(3, 3)
    rel = xy - np.array([3.0, 3.0])
    c, s = math.cos(th), math.sin(th)
    local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], -1)
    # valid ones: human 0 at 1.0 m, human 1 at 2.5 m; human 2 (0.54 m) is not observed
    np.testing.assert_allclose(near[0], [*(local[0] / 5.0), 1.0], atol=1e-5)
    np.testing.assert_allclose(near[1], [*(local[1] / 5.0), 1.0], atol=1e-5)
    np.testing.assert_allclose(near[2], [0.0, 0.0, 0.0])
    assert x.shape == (pc.obs_size,)
    # an observation tier's positions (a noisy or held track), not the simulator's: the same
    # humans observed at xy while the simulator holds them elsewhere give the same features
    elsewhere = sim.replace(humans=sim.humans.replace(xy=jnp.asarray(xy[::-1] + 2.0)))
    x_obs = np.asarray(ppo.features(pc, room_env, elsewhere, valid, jnp.asarray(xy)))
    np.testing.assert_array_equal(x_obs[-9:], x[-9:])


def test_reward_terms(room_env, room_state):
    """Progress = the drop in geodesic distance; success bonus on a stop at the goal, the stop
    penalty on a stop elsewhere, the collision penalty on contact, the step cost always."""
    pc = ppo.PPOConfig()
    penv = ppo.PPOEnv(room_env, pc)
    step = jitted(penv, "step")
    sim = _far_humans(room_state)
    goal = np.asarray(sim.ep.goal)
    # 1.5 m from the goal, facing it, in the open: a forward step gains its own length
    ang = math.atan2(3.2 - goal[1], 3.2 - goal[0])
    start = goal + 1.5 * np.array([math.cos(ang), math.sin(ang)])
    pose = jnp.array([start[0], start[1], ang + math.pi], jnp.float32)
    st = penv.reset(jax.random.PRNGKey(0)).replace(pipeline_state=sim.replace(pose=pose))

    def onehot(a):
        return jnp.eye(4)[a] * 3.0

    fwd = step(st, onehot(FORWARD))
    f = room_env.cfg.robot.forward_m
    np.testing.assert_allclose(float(fwd.metrics["progress_m"]), f, atol=0.03)
    np.testing.assert_allclose(float(fwd.reward), float(fwd.metrics["progress_m"]) - pc.step_cost, atol=1e-5)
    turn = step(st, onehot(LEFT))
    np.testing.assert_allclose(float(turn.reward), -pc.step_cost, atol=1e-6)
    wrong = step(st, onehot(STOP))
    assert float(wrong.done) == 1.0 and float(wrong.metrics["success"]) == 0.0
    np.testing.assert_allclose(float(wrong.reward), -pc.stop_penalty - pc.step_cost, atol=1e-6)
    at_goal = st.replace(pipeline_state=sim.replace(pose=jnp.array([goal[0], goal[1], 0.0], jnp.float32)))
    ok = step(at_goal, onehot(STOP))
    assert float(ok.metrics["success"]) == 1.0
    np.testing.assert_allclose(float(ok.reward), pc.success_bonus - pc.step_cost, atol=1e-5)
    # a human 0.3 m ahead: contact (and within personal space)
    hum = sim.humans.xy.at[0].set(jnp.asarray(start + 0.3 * np.array([-math.cos(ang), -math.sin(ang)])))
    hit = st.replace(pipeline_state=sim.replace(pose=pose, humans=sim.humans.replace(xy=hum)))
    out = step(hit, onehot(LEFT))
    assert float(out.done) == 1.0 and float(out.metrics["collision"]) == 1.0
    np.testing.assert_allclose(float(out.reward), -pc.collision_penalty - pc.psc_penalty - pc.step_cost, atol=1e-5)


def _np_policy(params_dir, x):
    """NumPy forward pass of a saved policy: normalise, swish MLP, linear head; argmax of the means."""
    z = dict(np.load(f"{params_dir}/params.npz"))
    h = (x - z["['normalizer'].mean"]) / z["['normalizer'].std"]
    p = "['policy']['params']"
    i = 0
    while f"{p}['MLP_0']['hidden_{i}']['kernel']" in z:
        h = h @ z[f"{p}['MLP_0']['hidden_{i}']['kernel']"] + z[f"{p}['MLP_0']['hidden_{i}']['bias']"]
        h = h / (1.0 + np.exp(-h))  # swish
        i += 1
    loc = h @ z[f"{p}['Dense_0']['kernel']"] + z[f"{p}['Dense_0']['bias']"]
    return int(np.argmax(loc)), loc


@pytest.fixture(scope="module")
def random_params(tmp_path_factory):
    """A freshly initialised policy with a non-trivial normaliser, saved as train-ppo saves it."""
    pc = ppo.PPOConfig(hidden=(16, 8))
    _, tmpl = ppo.params_template(pc)
    rng = np.random.default_rng(0)
    # weights of unit gain (1 / sqrt(fan in)) so that the actions vary with the input
    pol = jax.tree_util.tree_map(lambda a: jnp.asarray(rng.normal(size=a.shape) / math.sqrt(a.shape[0] if a.ndim == 2 else 10),
                                                       a.dtype), tmpl["policy"])
    norm = tmpl["normalizer"].replace(mean=jnp.asarray(rng.normal(size=pc.obs_size), jnp.float32),
                                      std=jnp.asarray(rng.uniform(0.5, 2.0, pc.obs_size), jnp.float32))
    d = tmp_path_factory.mktemp("ppo_params")
    save_params(d, pc, (norm, pol), {"note": "test"})
    return str(d), pc


def test_policy_matches_numpy_forward(room_env, room_state, random_params):
    """The loaded policy's action = argmax of the NumPy forward pass on the same features."""
    path, pc = random_params
    pol = ppo.make(room_env, path)
    act = jax.jit(lambda p, s: pol.act(p, pol.init(p, None, s), {"humans_valid": s.ep.human_valid, "humans_xy": s.humans.xy}, s)[1])
    feat = jax.jit(lambda s: ppo.features(pc, room_env, s, s.ep.human_valid))
    seen = set()
    rng = np.random.default_rng(1)
    for _ in range(24):
        x, y, th = rng.uniform(0.6, 5.8), rng.uniform(0.6, 5.8), rng.uniform(-math.pi, math.pi)
        sim = room_state.replace(pose=jnp.array([x, y, th], jnp.float32))
        want, loc = _np_policy(path, np.asarray(feat(sim), np.float64))
        if np.sort(loc)[-1] - np.sort(loc)[-2] < 1e-3:
            continue  # a near tie: float32 and float64 may differ
        assert int(act(pol.params, sim)) == want
        seen.add(want)
    assert len(seen) >= 2  # the cases exercise more than one action


def test_params_round_trip_and_errors(room_env, random_params, tmp_path):
    path, pc = random_params
    pc2, _, params = ppo.load_params(path)
    assert pc2 == pc
    z = np.load(f"{path}/params.npz")
    np.testing.assert_array_equal(np.asarray(params[0].mean), z["['normalizer'].mean"])
    with pytest.raises(ValueError, match="ppo_proximity"):
        ppo.make_proximity(room_env, path)  # a ppo policy under the proximity name
    with pytest.raises(ValueError, match="config.json and params.npz"):
        ppo.load_params(str(tmp_path))
    # config and params disagree (another network width): named, not a shape crash
    bad = tmp_path / "bad"
    save_params(bad, dataclasses.replace(pc, hidden=(16, 8)), ppo.load_params(path)[2])
    import json

    doc = json.loads((bad / "config.json").read_text())
    doc["ppo"]["hidden"] = [32, 8]
    (bad / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="wrong shape"):
        ppo.load_params(str(bad))
    with pytest.raises(ValueError, match="ppo.depth_w"):
        ppo.PPOConfig(depth_w=1)


def test_parse_params():
    from experiments.flags import parse_params

    assert parse_params(["d"], ["astar", "ppo", "ppo_proximity"]) == {"ppo": "d", "ppo_proximity": "d"}
    assert parse_params(["ppo_proximity=e"], ["ppo"]) == {"ppo_proximity": "e"}
    with pytest.raises(ValueError, match="METHOD must be one of"):
        parse_params(["astar=d"], ["astar"])
    with pytest.raises(ValueError, match="no PPO method"):
        parse_params(["d"], ["astar"])


def test_shipped_params_load(room_env):
    """Both shipped policies load and act (the README's `ppo` works out of the box)."""
    for name, make in (("ppo", ppo.make), ("ppo_proximity", ppo.make_proximity)):
        pc, _, _ = ppo.load_params(ppo.default_path(name == "ppo_proximity"))
        assert pc.proximity == (name == "ppo_proximity")
        pol = make(room_env)
        st = room_env.reset(jax.random.PRNGKey(0))
        a = pol.act(pol.params, pol.init(pol.params, st.obs, st.pipeline_state), st.obs, st.pipeline_state)[1]
        assert a.shape == () and a.dtype == jnp.int32


@pytest.mark.slow
def test_shipped_params_reproduce_the_published_episodes():
    """The shipped policies give the per-episode numbers published in docs/results/baselines_ppo
    (seed 0, episode 1, a short one; run on the preset now called socialnav_map_blocking):
    loading, features and the argmax all agree."""
    import csv
    import pathlib

    from envs.config import preset
    from envs.rollout import run_episodes
    from experiments.points import episode_keys

    env = SocialNavEnv(preset("socialnav_map_blocking"))
    rows = {r["method"]: r for r in csv.DictReader((pathlib.Path(__file__).resolve().parents[1] /
                                                      "docs/results/baselines_ppo/episodes.csv").open())
            if r["seed"] == "0" and r["episode"] == "1"}
    for name, make in (("ppo", ppo.make), ("ppo_proximity", ppo.make_proximity)):
        m = run_episodes(env, make(env), episode_keys(0, 2)[1:], slots=1)["metrics"]
        for k in ("SR", "H_Coll", "Final", "steps", "path_m"):
            assert float(m[k][0]) == pytest.approx(float(rows[name][k]), rel=1e-5), (name, k)


@pytest.mark.slow
def test_train_ppo_cli_then_evaluate(tmp_path, capsys):
    """`snmap train-ppo` writes loadable params and a curve; `snmap evaluate --methods ppo
    --params DIR` runs them; the shipped params run without --params."""
    import csv
    import json

    from experiments.cli import main

    d = tmp_path / "ppo"
    assert main(["train-ppo", "--timesteps", "10000", "--num-envs", "8", "--evals", "2", "--out", str(d)]) == 0
    rows = list(csv.DictReader((d / "curve.csv").read_text().splitlines()))
    assert len(rows) == 2 and int(rows[0]["env_steps"]) == 0 and int(rows[-1]["env_steps"]) >= 10000
    assert all(0.0 <= float(r["success"]) <= 1.0 for r in rows)
    assert (d / "curve.png").read_bytes()[:4] == b"\x89PNG"
    meta = json.loads((d / "config.json").read_text())
    assert meta["env_steps"] >= 10000 and meta["cpu_min"] > 0 and meta["ppo"]["proximity"] is False
    out = tmp_path / "ev"
    assert main(["evaluate", "--methods", "ppo,ppo_proximity", "--params", f"ppo={d}", "--episodes", "2",
                 "--batch", "2", "--out", str(out)]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["params"] == {"ppo": str(d)} and set(doc["methods"]) == {"ppo", "ppo_proximity"}
    for m in doc["methods"].values():
        assert 0.0 <= m["SR"]["mean"] <= 1.0
    capsys.readouterr()
    assert main(["evaluate", "--methods", "ppo_proximity", "--params", str(d), "--out", str(out)]) == 2
    assert "--params" in capsys.readouterr().err
