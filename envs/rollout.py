"""Batched lockstep rollouts: B episodes step together under vmap, finished ones are masked."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from envs.metrics import episode_metrics

__all__ = ["rollout", "rollout_batch"]


def rollout(env, policy, key, record: bool = False, params=None):
    """One episode for ``env.cfg.max_steps`` steps (finished steps masked).

    Returns a dict of per-episode results (success, collided, geodesic_m, path_m, steps,
    psc_steps, min_human_m, bumps, ok) and, with ``record``, the trajectory: robot [T+1, 3],
    humans [T+1, N, 3], actions [T].
    """
    state = env.reset(key)
    sim0 = state.pipeline_state
    p0 = policy.init(params, state.obs, sim0)

    def body(carry, _):
        st, ps = carry
        sim = st.pipeline_state
        ps, a = policy.act(params, ps, st.obs, sim)
        a = jnp.where(sim.done, 0, a)
        st2 = env.step(st, a)
        out = None
        if record:
            s2 = st2.pipeline_state
            out = (s2.pose, jnp.concatenate([s2.humans.xy, s2.humans.heading[:, None]], -1),
                   jnp.where(sim.done, -1, a))
        return (st2, ps), out

    (state, _), traj = jax.lax.scan(body, (state, p0), None, length=env.cfg.max_steps)
    sim = state.pipeline_state
    res = {"success": env.success(sim), "collided": sim.collided, "geodesic_m": sim.ep.geodesic_m,
           "path_m": sim.path_m, "steps": sim.t, "psc_steps": sim.psc_steps,
           "has_humans": jnp.any(sim.ep.human_valid), "min_human_m": sim.min_human_m,
           "bumps": sim.bumps, "ok": sim.ep.ok}
    if record:
        h0 = jnp.concatenate([sim0.humans.xy, sim0.humans.heading[:, None]], -1)
        res["robot"] = jnp.concatenate([sim0.pose[None], traj[0]], 0)
        res["humans"] = jnp.concatenate([h0[None], traj[1]], 0)
        res["actions"] = traj[2]
        res["start"] = sim0.ep.start
        res["goal"] = sim0.ep.goal
        res["human_valid"] = sim0.ep.human_valid
        res["occupancy"] = sim0.ep.heights > 0
    return res


@functools.lru_cache(maxsize=16)
def _compiled(env, init, act, record: bool, n_dev: int):
    from envs.baselines import Policy

    pol = Policy(init, act)
    fn = jax.vmap(lambda k, p: rollout(env, pol, k, record, p), in_axes=(0, None))
    if n_dev == 1:
        return jax.jit(fn)
    mesh = Mesh(np.array(jax.devices()[:n_dev]), ("b",))
    return jax.jit(jax.shard_map(fn, mesh=mesh, in_specs=(PartitionSpec("b"), PartitionSpec()),
                                 out_specs=PartitionSpec("b"), check_vma=False))


def rollout_batch(env, policy, keys, record: bool = False):
    """Run len(keys) episodes in lockstep, sharded over the host devices; numpy results.

    The compiled rollout is cached per (env, policy code, record); ``policy.params`` is a
    traced argument, so new hyperparameters reuse it."""
    n_dev = len(jax.devices())
    b = keys.shape[0]
    if b % n_dev:
        n_dev = 1
    out = _compiled(env, policy.init, policy.act, record, n_dev)(keys, policy.params)
    out = jax.tree_util.tree_map(np.asarray, out)
    out["metrics"] = {k: np.asarray(v) for k, v in episode_metrics(
        out["success"], out["collided"], out["geodesic_m"], out["path_m"], out["steps"],
        out["psc_steps"], out["has_humans"], out["min_human_m"], out["bumps"]).items()}
    return out
