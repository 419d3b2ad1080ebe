"""The Falcon benchmark's own "ORCA" (the paper's ORCA row): a velocity blend, not van den Berg's ORCA.

As released (shared notes, "Baselines"): the A* path is followed unless the nearest human is within
``active_m`` (2 m). Then, for each human farther than the combined radius (0.6 m), a term
relative velocity + unit(relative position) * (0.6 - d) / horizon (horizon 4); the terms are
averaged and added to the robot's velocity (one forward step along its heading if the last action
was forward, else zero), the sum clipped to one step; the target heading is
0.8 * heading(velocity) + 0.2 * heading(path), a linear blend of the two angles (not wrapped: a
quirk kept so the row compares like for like). A "stop" for a slow velocity is overwritten by the
heading logic in the released code, so this never stops away from the goal.

The humans are those the observation tier gives (``obs["humans_xy"]``, ``obs["humans_valid"]``;
the default ``oracle`` tier: the simulator's positions), velocities from two observations in a row.
Where the note is silent, RVO2's conventions: relative position = human - robot, relative velocity =
robot - human; velocities in m per simulator step; the released 0.25 m speed is the robot's step.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from envs.policy import Policy
from envs.baselines.astar import observed_humans, path_field, path_target
from envs.geometry import wrap_angle
from sncore.actions import FORWARD, LEFT, RIGHT, STOP

__all__ = ["blend_heading", "make", "orca_falcon"]


def blend_heading(pose, last_forward, hxy, hvel, valid, path_heading, step_m: float, combined_m: float = 0.6,
                  horizon: float = 4.0, active_m: float = 2.0, w_vel: float = 0.8):
    """The target heading (rad) and whether the blend is active (a human within ``active_m``)."""
    rel_p = hxy - pose[None, :2]
    d = jnp.linalg.norm(rel_p, axis=-1)
    active = jnp.any(valid & (d <= active_m))
    v_robot = jnp.where(last_forward, step_m, 0.0) * jnp.array([jnp.cos(pose[2]), jnp.sin(pose[2])])
    use = valid & (d > combined_m)
    unit = rel_p / jnp.maximum(d, 1e-9)[:, None]
    terms = (v_robot[None] - hvel) + unit * ((combined_m - d) / horizon)[:, None]
    n = jnp.maximum(jnp.sum(use), 1)
    avg = jnp.sum(jnp.where(use[:, None], terms, 0.0), 0) / n
    v = v_robot + avg
    speed = jnp.linalg.norm(v)
    v = jnp.where(speed > step_m, v / jnp.maximum(speed, 1e-9) * step_m, v)
    target = w_vel * jnp.arctan2(v[1], v[0]) + (1.0 - w_vel) * path_heading
    return jnp.where(active, target, path_heading), active


def orca_falcon(res: float, robot_radius: float, step_m: float, turn_deg: float, success_m: float = 0.2):
    tol = math.radians(turn_deg)

    def init(params, obs, sim):
        return {"field": path_field(sim, res, robot_radius), "prev_h": obs["humans_xy"],
                "prev_seen": obs["humans_valid"], "last": jnp.int32(STOP)}

    def act(params, st, obs, sim):
        pose, goal = obs["pose"], obs["goal"]
        hxy, seen, hvel = observed_humans(obs, st["prev_h"], st["prev_seen"])
        stg, no_path = path_target(st["field"], pose, goal, res)
        path_heading = jnp.arctan2(stg[1] - pose[1], stg[0] - pose[0])
        target, _ = blend_heading(pose, st["last"] == FORWARD, hxy, hvel, seen, path_heading, step_m)
        err = wrap_angle(target - pose[2])
        a = jnp.where(jnp.abs(err) < tol, FORWARD, jnp.where(err > 0, LEFT, RIGHT))
        dist = jnp.linalg.norm(goal - pose[:2])
        a = jnp.where((dist <= success_m * 0.9) | no_path, STOP, a).astype(jnp.int32)
        return {"field": st["field"], "prev_h": hxy, "prev_seen": seen, "last": a}, a

    return Policy(init, act, reads_depth=False)


def make(env) -> Policy:
    c = env.cfg
    return orca_falcon(env.res, c.robot.radius_m, c.robot.forward_m, c.robot.turn_deg, c.success_m)
