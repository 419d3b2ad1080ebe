"""A*: the human-blind shortest path on the true map (the benchmark's A* row).

Also the global path the ORCA baselines follow (``path_field``, ``path_target``).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from envs.policy import Policy
from envs.geometry import cell_of, wrap_angle
from sncore.actions import FORWARD, LEFT, RIGHT, STOP
from sncore.eikonal import distance_field, reachable

__all__ = ["astar", "make", "observed_humans", "path_field", "path_target"]


def _lookahead(field, r, c, n: int):
    """Follow the steepest 8-neighbour descent of ``field`` for n cells from (r, c)."""
    h, w = field.shape
    dr, dc = jnp.meshgrid(jnp.arange(-1, 2), jnp.arange(-1, 2), indexing="ij")
    for _ in range(n):
        rr, cc = jnp.clip(r + dr, 0, h - 1).ravel(), jnp.clip(c + dc, 0, w - 1).ravel()
        k = jnp.argmin(field[rr, cc])
        r, c = rr[k], cc[k]
    return r, c


def path_field(sim, res: float, robot_radius: float, extra_m: float = 0.1):
    """Geodesic distance to the goal (cells) on the true map inflated by the robot radius plus
    ``extra_m`` (so that the path keeps off the walls the robot would bump); where that closes a
    passage, the plain robot-radius field, raised so that descent leads back onto the stricter map."""
    ep = sim.ep
    walk = ep.clear_m - 1.4143 * res >= robot_radius + extra_m
    f = distance_field(walk, (ep.goal_field <= 0.0) & walk)
    return jnp.where(reachable(f), f, ep.goal_field + 1e4)


def path_target(field, pose, goal, res: float, lookahead_m: float = 0.4):
    """The point ``lookahead_m`` down the path from the robot (m), the goal itself when closer
    than twice that; and whether the robot's cell is cut off from the goal."""
    n = max(1, int(round(lookahead_m / res)))
    r, c = cell_of(pose[:2], res, field.shape)
    sr, sc = _lookahead(field, r, c, n)
    stg = jnp.array([sc, sr], jnp.float32) * res
    dist = jnp.linalg.norm(goal - pose[:2])
    return jnp.where(dist < 2 * lookahead_m, goal, stg), ~reachable(field[r, c])


def observed_humans(obs, prev_xy, prev_seen):
    """The humans as the observation tier gives them (not the simulator's state) and their
    velocities (m per step): ``obs["humans_xy"]`` float32[N, 2] (m), ``obs["humans_valid"]`` bool[N].
    A velocity needs two observations in a row (the fov tier's xy of an unseen person is not the
    robot's to read): a person just seen is taken as standing. Returns (xy, seen, vel)."""
    hxy, seen = obs["humans_xy"], obs["humans_valid"]
    return hxy, seen, jnp.where((seen & prev_seen)[:, None], hxy - prev_xy, 0.0)


def astar(res: float, robot_radius: float = 0.25, success_m: float = 0.2, turn_deg: float = 15.0,
          lookahead_m: float = 0.4, extra_m: float = 0.1, forced_forward: bool = False):
    """Human-blind shortest path on the true map (``path_field``, planned once per episode).

    Forward when the heading error to a point ``lookahead_m`` down the path is under
    ``turn_deg``, else turn toward it; stop within ``success_m`` of the goal or when the
    goal cannot be reached. ``forced_forward`` (the released benchmark's A*): after three turns
    in a row that alternate (left, right, left or the reverse) the next step is forward.
    """
    tol = math.radians(turn_deg)

    def init(params, obs, sim):
        return {"field": path_field(sim, res, robot_radius, extra_m), "last": jnp.int32(STOP),
                "alt": jnp.int32(0)}

    def act(params, st, obs, sim):
        pose, goal = obs["pose"], obs["goal"]
        field = st["field"]
        stg, _ = path_target(field, pose, goal, res, lookahead_m)
        dist = jnp.linalg.norm(goal - pose[:2])
        err = wrap_angle(jnp.arctan2(stg[1] - pose[1], stg[0] - pose[0]) - pose[2])
        turn = jnp.where(err > 0, LEFT, RIGHT)
        # after a blocked step, turn (toward the path) instead of pushing into the wall again
        a = jnp.where((jnp.abs(err) < tol) & ~obs["blocked"], FORWARD, turn)
        alt = st["alt"]
        if forced_forward:
            a = jnp.where(alt >= 3, FORWARD, a)
        r, c = cell_of(pose[:2], res, field.shape)
        no_path = ~reachable(sim.ep.goal_field[r, c])
        a = jnp.where((dist <= success_m * 0.9) | no_path, STOP, a).astype(jnp.int32)
        is_turn = (a == LEFT) | (a == RIGHT)
        last_turn = (st["last"] == LEFT) | (st["last"] == RIGHT)
        alt = jnp.where(is_turn, jnp.where(last_turn & (a != st["last"]), alt + 1, 1), 0)
        return {"field": field, "last": a, "alt": alt}, a

    return Policy(init, act, reads_depth=False)


def make(env) -> Policy:
    c = env.cfg
    return astar(env.res, c.robot.radius_m, c.success_m, c.astar_tolerance_deg or c.robot.turn_deg,
                 forced_forward=c.astar_forced_forward)
