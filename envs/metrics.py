"""Per-episode metrics of the benchmark (fractions in [0, 1]) and their aggregation."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["COLLIDERS", "OUTCOMES", "SOCIAL", "episode_metrics", "aggregate", "final_score", "social_metrics"]

# how an episode ended (the ``outcome`` code is the index)
OUTCOMES = ("success", "collision", "timeout", "stuck", "stopped_short")
# who closed the gap at a collision (the ``collision_by`` code is the index): nobody (no collision),
# the robot's move alone, the human's alone, both (or neither alone), a start inside the footprint
COLLIDERS = ("none", "robot", "human", "both", "start")
# the per-episode social metrics (docs/metrics.md), beside the benchmark's
SOCIAL = ["Timeout", "Stuck", "Stopped_short", "outcome", "collision_at_start", "collision_by",
          "time_to_goal_steps", "min_ttc_steps", "near_steps", "personal_steps", "min_wall_m", "turning_rad",
          "turns_per_m", "freezing_steps"]


def final_score(sr, spl, psc, h_coll):
    """0.4 SR + 0.2 SPL + 0.2 PSC + 0.2 (1 - H-Coll), all fractions."""
    return 0.4 * sr + 0.2 * spl + 0.2 * psc + 0.2 * (1.0 - h_coll)


def social_metrics(success, collided, steps, path_m, social: dict, cfg) -> dict:
    """The per-episode social metrics (``SOCIAL``) from an episode's end state: ``social`` holds
    ``stopped`` and the ``envs.env.Tally`` fields, ``cfg`` the EnvConfig (its ``metrics``
    thresholds, the robot's step). Undefined values (the time to goal of a failure) read inf."""
    success = jnp.asarray(success, bool)
    collided = jnp.asarray(collided, bool)
    steps = jnp.asarray(steps, jnp.int32)
    stopped = jnp.asarray(social["stopped"], bool)
    stuck = (steps - jnp.asarray(social["progress_t"], jnp.int32)) >= cfg.metrics.stuck_steps
    outcome = jnp.where(success, 0, jnp.where(collided, 1, jnp.where(stopped, 4, jnp.where(stuck, 3, 2))))
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return {"Timeout": f32(outcome == 2), "Stuck": f32(outcome == 3), "Stopped_short": f32(outcome == 4),
            "outcome": f32(outcome),
            "collision_at_start": f32(jnp.asarray(social["start_overlap"], bool) | (collided & (steps == 1))),
            "collision_by": f32(social["collider"]),
            "time_to_goal_steps": jnp.where(success, f32(steps), jnp.inf),
            "min_ttc_steps": f32(social["min_ttc"]),
            "near_steps": f32(social["inner_steps"]), "personal_steps": f32(social["outer_steps"]),
            "min_wall_m": f32(social["min_wall_m"]), "turning_rad": f32(social["turning_rad"]),
            "turns_per_m": f32(social["turns"]) / jnp.maximum(f32(path_m), cfg.robot.forward_m),
            "freezing_steps": f32(social["freeze_steps"])}


def episode_metrics(success, collided, geodesic_m, path_m, steps, psc_steps, has_humans,
                    min_human_m, bumps, human_deviation_m=None, human_extra_path_m=None, social=None, cfg=None):
    """Arrays of shape [E] -> dict of per-episode metric arrays.

    With ``social`` (``stopped`` and the ``envs.env.Tally`` fields) and ``cfg``, the social
    metrics too (``social_metrics``).

    With the disturbance measures (humans that react to the robot): ``human_deviation_m``, the
    mean over steps of the mean distance of a human from where it would be in the same episode
    without the robot, and ``human_extra_path_m``, the path the humans walked minus the path
    they would have walked (m; both 0 for humans that ignore the robot).

    SPL = success * l / max(l, p); PSC = steps with every human >= psc_m away / steps taken
    (1 with no humans); Final uses the per-episode values, so its mean is the Final Score.
    """
    success = jnp.asarray(success, jnp.float32)
    coll = jnp.asarray(collided, jnp.float32)
    l = jnp.asarray(geodesic_m, jnp.float32)
    p = jnp.asarray(path_m, jnp.float32)
    spl = success * l / jnp.maximum(jnp.maximum(l, p), 1e-6)
    steps_taken = steps
    steps = jnp.maximum(jnp.asarray(steps, jnp.float32), 1.0)
    psc = jnp.where(has_humans, jnp.asarray(psc_steps, jnp.float32) / steps, 1.0)
    out = {"SR": success, "SPL": spl, "PSC": psc, "H_Coll": coll,
           "Final": final_score(success, spl, psc, coll),
           "path_m": p, "steps": steps, "min_human_m": jnp.asarray(min_human_m, jnp.float32),
           "wall_bumps": jnp.asarray(bumps, jnp.float32)}
    if human_deviation_m is not None:
        out["H_dev_m"] = jnp.asarray(human_deviation_m, jnp.float32)
    if human_extra_path_m is not None:
        out["H_extra_m"] = jnp.asarray(human_extra_path_m, jnp.float32)
    if social is not None:
        out.update(social_metrics(success, collided, steps_taken, path_m, social, cfg))
    return out


def aggregate(per_episode: dict) -> dict:
    """Mean, std and a 95% normal-approximation interval of each metric over episodes."""
    out = {}
    for k, v in per_episode.items():
        v = np.asarray(v, np.float64)
        v = v[np.isfinite(v)]
        n = max(len(v), 1)
        mean = float(v.mean()) if len(v) else float("nan")
        std = float(v.std(ddof=1)) if len(v) > 1 else 0.0
        half = 1.96 * std / np.sqrt(n)
        out[k] = {"mean": mean, "std": std, "ci95": [mean - half, mean + half]}
    return out
