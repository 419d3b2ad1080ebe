"""Beeline: a method of one's own, in full (docs/own_method.md).

The robot heads straight for the goal with no map: it turns toward the goal's bearing and steps
forward when it faces it, unless its depth camera sees something nearer than ``wall_m`` ahead or
an observed human stands within ``clearance_m`` in front of it; then it turns away (left), and
after a blocked step it keeps turning for ``escape_steps`` steps. It stops at the goal.

Evaluate it beside SocialNav-Map and A* on the same episodes:

    snmap evaluate --methods examples.beeline:make,socialnav_map,astar --paired-with socialnav_map

``make(env, **settings)`` follows ``envs.policy``: it returns a ``Policy`` whose ``init`` and
``act`` are plain module-level functions and whose settings travel as ``params`` (a pytree of
arrays, traced), so every setting shares one compiled program; ``--set clearance_m=0.5`` reaches
``make`` as a keyword.
"""

from __future__ import annotations

import jax.numpy as jnp

from envs.policy import Policy
from sncore.actions import FORWARD, LEFT, RIGHT, STOP


def init(params, obs, sim):
    """Policy state: steps left to keep turning after a blocked step (int32)."""
    return jnp.int32(0)


def act(params, escape, obs, sim):
    """One step: (state, action int32). Reads the observation only (``sim`` is the simulator's
    state, which a method honest to its sensors leaves alone)."""
    pose, goal = obs["pose"], obs["goal"]  # world x, y, heading (m, rad); goal x, y (m)
    to = goal - pose[:2]
    dist = jnp.linalg.norm(to)
    err = jnp.arctan2(jnp.sin(jnp.arctan2(to[1], to[0]) - pose[2]), jnp.cos(jnp.arctan2(to[1], to[0]) - pose[2]))
    # the depth image's middle third of columns: the nearest return ahead (0 = no return)
    depth = obs["depth"]
    w = depth.shape[1]
    mid = depth[:, w // 3: w - w // 3]
    near_wall = jnp.any((mid > 0) & (mid < params["wall_m"]))
    # an observed human ahead (within +-45 degrees) closer than clearance_m
    rel = obs["humans_xy"] - pose[None, :2]
    ahead = rel @ jnp.array([jnp.cos(pose[2]), jnp.sin(pose[2])])
    side = rel @ jnp.array([-jnp.sin(pose[2]), jnp.cos(pose[2])])
    in_way = obs["humans_valid"] & (ahead > 0) & (jnp.abs(side) < ahead) & (jnp.hypot(ahead, side) < params["clearance_m"])
    escape = jnp.where(obs["blocked"], params["escape_steps"], jnp.maximum(escape - 1, 0))
    facing = jnp.abs(err) < params["tolerance_rad"]
    toward = jnp.where(err > 0, LEFT, RIGHT)
    action = jnp.where(facing & ~near_wall & ~jnp.any(in_way) & (escape == 0), FORWARD,
                       jnp.where((escape > 0) | near_wall | jnp.any(in_way), LEFT, toward))
    action = jnp.where(dist <= params["stop_m"], STOP, action)
    return escape, action.astype(jnp.int32)


def make(env, clearance_m: float = 1.0, wall_m: float = 0.6, escape_steps: int = 4, stop_m: float = 0.18):
    """Beeline on ``env`` (an ``envs.env.SocialNavEnv``): ``clearance_m`` (m) to a human ahead
    before turning away, ``wall_m`` (m) to a depth return ahead, ``escape_steps`` of turning after
    a blocked step, ``stop_m`` (m) from the goal to stop (success needs ``env.cfg.success_m``)."""
    for name, v, lo, hi in (("clearance_m", clearance_m, 0.0, 10.0), ("wall_m", wall_m, 0.0, 5.0),
                            ("escape_steps", escape_steps, 0, 100), ("stop_m", stop_m, 0.0, 1.0)):
        if not lo <= v <= hi:
            raise ValueError(f"{name} must be in [{lo}, {hi}]; got {v!r}")
    tolerance = jnp.deg2rad(env.cfg.robot.turn_deg) / 2  # within half a turn step: facing the goal
    params = {"clearance_m": jnp.float32(clearance_m), "wall_m": jnp.float32(wall_m),
              "escape_steps": jnp.int32(escape_steps), "stop_m": jnp.float32(stop_m),
              "tolerance_rad": jnp.float32(tolerance)}
    return Policy(init, act, params)
