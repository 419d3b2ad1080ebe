"""The policy protocol: what the episode pool steps and every method (baseline or SocialNav-Map)
provides.

A ``Policy`` is ``init(params, obs, sim) -> pstate`` and ``act(params, pstate, obs, sim) ->
(pstate, action)``: ``params`` is a pytree passed to the rollout as a traced argument (so new
hyperparameters do not recompile), ``obs`` the observation (``SocialNavEnv.observe``), ``sim`` the
simulator state (baselines that the benchmark gives the true map or oracle humans, A* and ORCA,
read it there; SocialNav-Map reads only ``obs``), ``action`` an int32 code of ``sncore.actions``.

``explain`` (optional) is ``act`` that also returns what a renderer may draw:
``explain(params, pstate, obs, sim) -> (pstate, action, drawables)`` with ``drawables`` a dict of
arrays in world coordinates (metres) and in the method's own map (``DRAWABLES`` lists the keys
``snmap render`` reads; a method returns those it has). ``summary`` (optional) is
``summary(pstate) -> {name: scalar}``, read when an episode ends and returned among its results.
``init``, ``act`` and ``summary`` are jitted inside the pool, so they must be wrapped
(``static_fn``) when they close over configuration.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

__all__ = ["DRAWABLES", "Policy", "static_fn"]

# the drawable internals ``explain`` may return: points in world coordinates (m); map layers [W, W] in
# the method's own map frame (row 0 at the bottom), ``map_cells_xy`` placing each cell in the world
DRAWABLES = {
    "path": "[P, 2] the planned path",
    "short_term_goal": "[2] the point the next action heads for",
    "goal": "[2] the goal the planner aims at (the intermediate goal when there is one)",
    "predictions": "{label: [N, K, 2]} predicted trajectories per human (K future positions)",
    "map_obstacles": "bool[W, W] the method's obstacles (depth and collision marks)",
    "map_dynamic": "float[W, W] the dynamic layer's remaining life in [0, 1] (0: none)",
    "map_field": "float[W, W] the planner's distance field (cells; unreachable: sncore.eikonal.reachable False)",
    "map_cells_xy": "[W, W, 2] the world position of each map cell's centre",
}


class Policy(NamedTuple):
    init: Callable
    act: Callable
    params: object = None
    # False: init/act never read obs["depth"]; the rollout then uses ``env.without_depth()``
    # (the same episodes without rendering the camera, most of a simulator step's cost)
    reads_depth: bool = True
    explain: Callable | None = None
    # optional: summary(pstate) -> {name: scalar} read when an episode ends and returned with its
    # results (what a composite policy counts, e.g. ``experiments.mechanism``)
    summary: Callable | None = None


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
