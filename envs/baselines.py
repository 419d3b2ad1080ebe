"""Policies for the simulator, and the baselines.

A ``Policy`` is ``init(params, obs, sim) -> pstate`` and ``act(params, pstate, obs, sim) ->
(pstate, action)`` with ``params`` a pytree passed to the rollout as a traced argument (so
new hyperparameters do not recompile). ``sim`` is the simulator state: baselines that the
benchmark gives the true map (A*) read it there; SocialNav-Map reads only ``obs``.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax.numpy as jnp

from envs.env import FORWARD, LEFT, RIGHT, STOP, _wrap
from sncore.eikonal import distance_field

__all__ = ["Policy", "astar"]


class Policy(NamedTuple):
    init: Callable
    act: Callable
    params: object = None


def _cell(pose, res, shape):
    c = jnp.clip(jnp.round(pose[0] / res).astype(jnp.int32), 0, shape[1] - 1)
    r = jnp.clip(jnp.round(pose[1] / res).astype(jnp.int32), 0, shape[0] - 1)
    return r, c


def _lookahead(field, r, c, n: int):
    """Follow the steepest 8-neighbour descent of ``field`` for n cells from (r, c)."""
    h, w = field.shape
    dr, dc = jnp.meshgrid(jnp.arange(-1, 2), jnp.arange(-1, 2), indexing="ij")
    for _ in range(n):
        rr, cc = jnp.clip(r + dr, 0, h - 1).ravel(), jnp.clip(c + dc, 0, w - 1).ravel()
        k = jnp.argmin(field[rr, cc])
        r, c = rr[k], cc[k]
    return r, c


def astar(res: float, robot_radius: float = 0.25, success_m: float = 0.2, turn_deg: float = 15.0,
          lookahead_m: float = 0.4, extra_m: float = 0.1):
    """Human-blind shortest path on the true map.

    Plans once per episode on the map inflated by the robot radius plus ``extra_m`` (so that
    the path keeps off the walls the robot would bump); where that closes a passage, on the
    plain robot-radius map.

    Forward when the heading error to a point ``lookahead_m`` down the path is under
    ``turn_deg``, else turn toward it; stop within ``success_m`` of the goal or when the
    goal cannot be reached.
    """
    n = max(1, int(round(lookahead_m / res)))
    tol = math.radians(turn_deg)

    def init(params, obs, sim):
        ep = sim.ep
        walk = ep.clear_m - 1.4143 * res >= robot_radius + extra_m
        goal_cell = ep.goal_field <= 0.0
        f = distance_field(walk, goal_cell & walk)
        # off the stricter map (or cut off from it), fall back to the plain field, raised so
        # that descent leads back onto the stricter map
        return jnp.where(f < 5e5, f, ep.goal_field + 1e4)

    def act(params, field, obs, sim):
        h, w = field.shape
        pose, goal = obs["pose"], obs["goal"]
        r, c = _cell(pose, res, field.shape)
        sr, sc = _lookahead(field, r, c, n)
        stg = jnp.array([sc, sr], jnp.float32) * res
        dist = jnp.linalg.norm(goal - pose[:2])
        stg = jnp.where(dist < 2 * lookahead_m, goal, stg)
        err = _wrap(jnp.arctan2(stg[1] - pose[1], stg[0] - pose[0]) - pose[2])
        turn = jnp.where(err > 0, LEFT, RIGHT)
        # after a blocked step, turn (toward the path) instead of pushing into the wall again
        a = jnp.where((jnp.abs(err) < tol) & ~obs["blocked"], FORWARD, turn)
        no_path = sim.ep.goal_field[r, c] > 5e5
        a = jnp.where((dist <= success_m * 0.9) | no_path, STOP, a)
        return field, a.astype(jnp.int32)

    return Policy(init, act)


def socialnav_map(static, hyper=None, variant: str = "socialnav_map"):
    """SocialNav-Map (``sncore.policy``) as a simulator policy; params = its SNMConfig."""
    from sncore import policy as snm

    cfg = snm.make_config(static, hyper, variant)

    def init(params, obs, sim):
        return snm.init(params, obs)

    def act(params, pstate, obs, sim):
        pstate, action, _ = snm.act(params, pstate, obs)
        return pstate, action

    return Policy(_static_fn(init), _static_fn(act), cfg)


class _static_fn:
    """Hashable wrapper so equal policies share a compiled rollout (keyed by code and config)."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, *a):
        return self.fn(*a)

    def __hash__(self):
        return hash(self.fn.__code__)

    def __eq__(self, other):
        return isinstance(other, _static_fn) and self.fn.__code__ == other.fn.__code__
