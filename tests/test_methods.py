"""The methods layer: one registry, and the drawable internals a method gives the renderer."""

import jax
import numpy as np

from envs.config import CameraConfig, EnvConfig, HumanConfig, SceneConfig
from envs.env import SocialNavEnv
from envs.policy import DRAWABLES
from experiments.methods import BASELINES, METHODS, method_registry
from sncore.variants import VARIANTS
from tests.programs import jitted

SMALL = EnvConfig(scene=SceneConfig(size_m=6.4, geodesic_min_m=1.5, geodesic_max_m=6.0, furniture=2),
                  camera=CameraConfig(width=16, height=12),
                  humans=HumanConfig(fixed_count=2, min_humans=0, max_humans=2), max_steps=12)


def test_one_registry_holds_every_baseline_and_variant():
    reg = method_registry()
    assert set(reg) == set(METHODS) == set(BASELINES) | set(VARIANTS)
    assert reg["astar"](SocialNavEnv(SMALL)).explain is None  # a baseline draws nothing of its own


def test_explain_acts_as_act_and_places_its_map_in_the_world():
    """``explain`` returns act's state and action bit for bit; the drawables have the documented
    keys; the map cell under the robot lies within a cell of the robot's true position, and the
    planned path starts there (a wrong window origin or rotation moves them by metres)."""
    env = SocialNavEnv(SMALL)
    pol = method_registry()["socialnav_map"](env)
    res = pol.params.shapes.resolution_m
    st = jitted(env, "reset")(jax.random.PRNGKey(3))
    init = jax.jit(lambda s: pol.init(pol.params, s.obs, s.pipeline_state))
    act = jax.jit(lambda p, s: pol.act(pol.params, p, s.obs, s.pipeline_state))
    explain = jax.jit(lambda p, s: pol.explain(pol.params, p, s.obs, s.pipeline_state))
    step = jitted(env, "step")
    ps = init(st)
    for _ in range(4):
        ps1, a1 = act(ps, st)
        ps2, a2, d = explain(ps, st)
        assert int(a1) == int(a2)
        assert all(np.array_equal(x, y) for x, y in zip(jax.tree_util.tree_leaves(ps1), jax.tree_util.tree_leaves(ps2)))
        assert set(d) == set(DRAWABLES)
        W = pol.params.shapes.window_cells
        assert d["map_cells_xy"].shape == (W, W, 2) and d["map_field"].shape == (W, W)
        life = np.asarray(d["map_dynamic"])
        assert life.min() >= 0 and life.max() <= 1
        robot = np.asarray(st.pipeline_state.pose[:2])
        cells = np.asarray(d["map_cells_xy"]).reshape(-1, 2)
        assert np.min(np.linalg.norm(cells - robot, axis=1)) <= res * 0.75  # some cell centre under the robot
        assert np.linalg.norm(np.asarray(d["path"])[0] - robot) <= 1.5 * res
        # the goal lies inside this small scene's window: drawn where it truly is
        assert np.linalg.norm(np.asarray(d["goal"]) - np.asarray(st.pipeline_state.ep.goal)) <= 1.5 * res
        # columns run along the map's x axis (the start heading), rows along its y axis
        th = float(ps.start[2])
        xy = np.asarray(d["map_cells_xy"], np.float64)
        np.testing.assert_allclose(xy[5, 6] - xy[5, 5], res * np.array([np.cos(th), np.sin(th)]), atol=1e-4)
        np.testing.assert_allclose(xy[6, 5] - xy[5, 5], res * np.array([-np.sin(th), np.cos(th)]), atol=1e-4)
        ps, st = ps1, step(st, a1)
