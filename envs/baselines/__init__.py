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


class static_fn:
    """Hashable wrapper so equal policies share a compiled rollout (keyed by code and config)."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, *a):
        return self.fn(*a)

    def __hash__(self):
        return hash(self.fn.__code__)

    def __eq__(self, other):
        return isinstance(other, static_fn) and self.fn.__code__ == other.fn.__code__


# method name -> module under envs.baselines (its ``make(env)`` builds the policy)
REGISTRY = {
    "astar": "astar",
    "orca": "orca",
    "orca_falcon": "orca_falcon",
}


def make(name: str, env) -> Policy:
    if name not in REGISTRY:
        raise ValueError(f"unknown baseline {name!r}; allowed: {sorted(REGISTRY)}")
    return importlib.import_module(f"envs.baselines.{REGISTRY[name]}").make(env)

