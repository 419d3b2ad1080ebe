"""The lockstep pool (every slot of a device vmapped, finished ones masked, refills batched)
against the serial pool on the same episodes."""

import dataclasses

import jax
import numpy as np
import pytest

from envs.env import SocialNavEnv
from envs.rollout import default_pool, run_episodes
from tests.programs import jitted
from tests.test_presets import small

DISCRETE = ("success", "collided", "steps", "psc_steps", "has_humans", "bumps", "ok", "redraws", "actions",
            "present", "human_valid", "occupancy")


@pytest.fixture(scope="module")
def env():
    return SocialNavEnv(dataclasses.replace(small("socialnav_map", max_humans=3, min_humans=2,
                                                  area_per_human_m2=8.0), max_steps=60))


@pytest.fixture(scope="module")
def astar_policy(env):
    from envs.baselines.astar import astar

    return astar(env.res, env.cfg.robot.radius_m, env.cfg.success_m, env.cfg.robot.turn_deg)


def _keys(n):
    return jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(7), i))(np.arange(n))


def _fields(out):
    f = {k: np.asarray(v) for k, v in out.items() if k != "metrics"}
    f.update({f"metrics.{k}": np.asarray(v) for k, v in out["metrics"].items()})
    return f


def _serial_and_lockstep(env, pol, slots, parallel=False):
    keys = _keys(11)  # more episodes than slots: slots are refilled, episodes end at different steps
    serial = _fields(run_episodes(env, pol, keys, slots=3, record=True, pool="serial"))
    lock = _fields(run_episodes(env, pol, keys, slots=slots, record=True, pool="lockstep", parallel=parallel))
    assert serial["steps"].min() < serial["steps"].max() and set(lock) == set(serial)
    return serial, lock


def test_lockstep_pool_equals_serial_pool_bit_for_bit_at_one_slot_per_device(env, astar_policy):
    serial, lock = _serial_and_lockstep(env, astar_policy, slots=2)
    for k in serial:
        np.testing.assert_array_equal(lock[k], serial[k], err_msg=k)


def test_lockstep_pool_at_four_slots_per_device_keeps_every_outcome(env, astar_policy):
    """Four slots per device: XLA:CPU computes cos/sin of a vector of headings with its vector
    routines, which can round the last bit otherwise than the scalar ones (measured: the robot's
    x 1 ulp off after a turn). Every action, step count and outcome is the same; lengths agree
    to 1e-5 m."""
    serial, lock = _serial_and_lockstep(env, astar_policy, slots=8)
    for k in serial:
        if k in DISCRETE or serial[k].dtype.kind in "biu":
            np.testing.assert_array_equal(lock[k], serial[k], err_msg=k)
        else:
            np.testing.assert_allclose(lock[k], serial[k], rtol=0, atol=1e-5, err_msg=k)


@pytest.mark.slow
def test_lockstep_pool_with_the_natively_batched_solver_equals_serial_for_socialnav_map(env):
    """SocialNav-Map, the lockstep pool with the solver's loops batched natively (the GPU layout,
    ``parallel_vmap``), one slot per device: every field of every episode as the serial pool."""
    from experiments.methods import method_registry

    from sncore.eikonal import parallel_vmap

    pol = method_registry()["socialnav_map"](env)
    serial, lock = _serial_and_lockstep(env, pol, slots=2, parallel=True)
    for k in serial:
        np.testing.assert_array_equal(lock[k], serial[k], err_msg=k)
    # the policy step traced in that layout holds no grid-by-grid loop (solver, stamping)
    st = jitted(env, "reset")(_keys(1)[0])
    ps = pol.init(pol.params, st.obs, st.pipeline_state)
    two = jax.tree_util.tree_map(lambda x: jax.numpy.stack([x, x]), (ps, st.obs, st.pipeline_state))
    with parallel_vmap():
        jp = str(jax.make_jaxpr(jax.vmap(lambda p, o, s: pol.act(pol.params, p, o, s)))(*two))
    assert "custom_vmap_call" not in jp


def test_pool_names_are_checked_and_the_cpu_default_is_serial(env, astar_policy):
    with pytest.raises(ValueError, match="pool must be one of"):
        run_episodes(env, astar_policy, _keys(2), pool="parallel")
    with pytest.raises(ValueError, match="only the lockstep pool"):
        run_episodes(env, astar_policy, _keys(2), pool="serial", parallel=True)
    assert default_pool() == "serial"
