"""ORCA (van den Berg, Guy, Lin, Manocha 2011, "Reciprocal n-body collision avoidance"), batched.

The robot's new velocity is the one closest to its preferred velocity (along the true map's
shortest path, as A*) inside the speed circle and every human's ORCA half-plane, found by RVO2's
linear programs (``envs.rvo``, which the simulator's ORCA crowds use too).

Units: metres and simulator steps (velocities in m per step; the time horizon in steps). Humans
as the observation tier gives them (``obs["humans_xy"]``, ``obs["humans_valid"]``; the default
``oracle`` tier: the simulator's positions), each one's velocity from its last two observations
(a person not observed at the step before is taken as standing). The velocity becomes a
discrete action: turn toward it, forward when aligned, turn in place (the only way to wait
without ending the episode) when it is near zero.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp

from envs.baselines.astar import observed_humans, path_field, path_target
from envs.geometry import wrap_angle
from envs.policy import Policy
from envs.rvo import orca_lines, solve
from sncore.actions import FORWARD, LEFT, RIGHT, STOP
from sncore.fields import check_range

__all__ = ["ORCAConfig", "make", "orca"]

@dataclasses.dataclass(frozen=True)
class ORCAConfig:
    time_horizon_steps: float = 10.0  # tau: avoid collisions this many steps ahead
    neighbor_dist_m: float = 3.0  # humans farther than this get no half-plane
    radius_margin_m: float = 0.05  # added to robot radius + human radius
    min_speed_frac: float = 0.2  # below this fraction of the step: wait (turn in place)

    def __post_init__(self):
        check_range("orca.time_horizon_steps", self.time_horizon_steps, 1.0, 1000.0)
        check_range("orca.neighbor_dist_m", self.neighbor_dist_m, 0.0, 100.0)
        check_range("orca.radius_margin_m", self.radius_margin_m, 0.0, 1.0)
        check_range("orca.min_speed_frac", self.min_speed_frac, 0.0, 1.0)


def orca(res: float, robot_radius: float, human_radius: float, max_speed: float, turn_deg: float,
         success_m: float = 0.2, responsibility: float = 1.0, cfg: ORCAConfig = ORCAConfig()):
    """The ORCA baseline as a simulator policy. ``max_speed``: the forward step (m per step);
    ``responsibility``: the share of each avoidance the robot takes (1: humans do not react)."""
    tol = math.radians(turn_deg)

    def init(params, obs, sim):
        return {"field": path_field(sim, res, robot_radius), "prev_pose": obs["pose"],
                "prev_h": obs["humans_xy"], "prev_seen": obs["humans_valid"]}

    def act(params, st, obs, sim):
        pose, goal = obs["pose"], obs["goal"]
        hxy, seen, hvel = observed_humans(obs, st["prev_h"], st["prev_seen"])
        valid = seen & (jnp.linalg.norm(hxy - pose[None, :2], axis=-1) <= cfg.neighbor_dist_m)
        vel = pose[:2] - st["prev_pose"][:2]
        stg, no_path = path_target(st["field"], pose, goal, res)
        to = stg - pose[:2]
        dist_goal = jnp.linalg.norm(goal - pose[:2])
        pref_speed = jnp.minimum(max_speed, dist_goal)
        pref = to / jnp.maximum(jnp.linalg.norm(to), 1e-9) * pref_speed
        comb = jnp.full(hxy.shape[0], robot_radius + human_radius + cfg.radius_margin_m)
        point, direction = orca_lines(pose[:2], vel, hxy, hvel, comb, cfg.time_horizon_steps, responsibility)
        v = solve(point, direction, valid, max_speed, pref)
        speed = jnp.linalg.norm(v)
        moving = speed >= cfg.min_speed_frac * max_speed
        aim = jnp.where(moving, jnp.arctan2(v[1], v[0]), jnp.arctan2(to[1], to[0]))
        err = wrap_angle(aim - pose[2])
        turn = jnp.where(err > 0, LEFT, RIGHT)
        a = jnp.where(moving & (jnp.abs(err) < tol) & ~obs["blocked"], FORWARD, turn)
        a = jnp.where((dist_goal <= success_m * 0.9) | no_path, STOP, a)
        return {"field": st["field"], "prev_pose": pose, "prev_h": hxy, "prev_seen": seen}, a.astype(jnp.int32)

    return Policy(init, act, reads_depth=False)


def make(env) -> Policy:
    c = env.cfg
    return orca(env.res, c.robot.radius_m, c.humans.radius_m, c.robot.forward_m, c.robot.turn_deg, c.success_m,
                responsibility=0.5 if c.humans.react_to_robot else 1.0)
