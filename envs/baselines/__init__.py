"""Policies for the simulator: the protocol, and the baselines (one module each).

A ``Policy`` is ``init(params, obs, sim) -> pstate`` and ``act(params, pstate, obs, sim) ->
(pstate, action)`` with ``params`` a pytree passed to the rollout as a traced argument (so
new hyperparameters do not recompile). ``sim`` is the simulator state: baselines that the
benchmark gives the true map or oracle humans (A*, ORCA) read it there; SocialNav-Map reads only
``obs`` (its adapter lives in ``experiments.methods``: ``envs`` imports nothing of the method
but the solver).

Adding a baseline: one module here with ``make(env) -> Policy``, one line in ``REGISTRY``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import NamedTuple

__all__ = ["REGISTRY", "Policy", "make", "static_fn"]


class Policy(NamedTuple):
    init: Callable
    act: Callable
    params: object = None
    # False: init/act never read obs["depth"]; the rollout then uses ``env.without_depth()``
    # (the same episodes without rendering the camera, most of a simulator step's cost)
    reads_depth: bool = True


class static_fn:
    """Hashable wrapper so equal policies share a compiled rollout: keyed by the function's code
    and ``key``, which must name whatever static configuration its closure holds (two closures
    of the same code with different ``key`` compile separately)."""

    def __init__(self, fn, key=None):
        self.fn = fn
        self.key = key

    def __call__(self, *a):
        return self.fn(*a)

    def __hash__(self):
        return hash((self.fn.__code__, self.key))

    def __eq__(self, other):
        return isinstance(other, static_fn) and (self.fn.__code__, self.key) == (other.fn.__code__, other.key)


# method name -> module under envs.baselines (its ``make(env)`` builds the policy; ``module:factory``
# names another factory of that module)
REGISTRY = {
    "astar": "astar",
    "orca": "orca",
    "orca_falcon": "orca_falcon",
    "ppo": "ppo",
    "ppo_proximity": "ppo:make_proximity",
}


def make(name: str, env, **kw) -> Policy:
    """Build baseline ``name`` for ``env``; ``kw`` go to its factory (``ppo``: ``path``)."""
    if name not in REGISTRY:
        raise ValueError(f"unknown baseline {name!r}; allowed: {sorted(REGISTRY)}")
    module, _, factory = REGISTRY[name].partition(":")
    return getattr(importlib.import_module(f"envs.baselines.{module}"), factory or "make")(env, **kw)

