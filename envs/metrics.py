"""Per-episode metrics of the benchmark (fractions in [0, 1]) and their aggregation."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["episode_metrics", "aggregate", "final_score"]


def final_score(sr, spl, psc, h_coll):
    """0.4 SR + 0.2 SPL + 0.2 PSC + 0.2 (1 - H-Coll), all fractions."""
    return 0.4 * sr + 0.2 * spl + 0.2 * psc + 0.2 * (1.0 - h_coll)


def episode_metrics(success, collided, geodesic_m, path_m, steps, psc_steps, has_humans,
                    min_human_m, bumps, human_deviation_m=None, human_extra_path_m=None):
    """Arrays of shape [E] -> dict of per-episode metric arrays.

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
