"""Jitted environment functions shared across the tests of one process.

``jax.jit(env.reset)`` makes a new jitted function each time it is written: each call traces and
lowers the reset again (1.5-2.5 s for the tests' small scene, even when the persistent cache then
serves the compiled program). ``jitted(env, "reset")`` is one jitted function per environment
(equal environments share it: they compare and hash by content)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np


@functools.lru_cache(maxsize=None)
def jitted(env, name: str):
    """``jax.jit(getattr(env, name))``, made once per (environment, name)."""
    return jax.jit(getattr(env, name))


def stepped(env, key, actions, pick):
    """One episode reset from ``key`` and stepped through ``actions`` by the shared jitted reset
    and step (a loop of sub-millisecond calls: far cheaper in a test than compiling a scanned
    rollout of its own). ``pick(prev, sim)`` (the simulator states before and after a step)
    returns the arrays to keep; returns (the reset state, the kept arrays stacked over the steps)."""
    reset, step = jitted(env, "reset"), jitted(env, "step")
    first = st = reset(key)
    rows = []
    for a in actions:
        prev = st.pipeline_state
        st = step(st, jnp.int32(a))
        rows.append(jax.tree_util.tree_map(np.asarray, pick(prev, st.pipeline_state)))
    return first, stacked(rows)


def stacked(states):
    """A list of pytrees as one pytree of numpy arrays stacked on a new first axis."""
    return jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(v) for v in x]), *states)
