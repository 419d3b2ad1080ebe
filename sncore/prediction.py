"""Human trajectory prediction [paper eqs. 11-13]: history (least squares), orientation, fusion.

Positions are in metres in any fixed frame (world here), headings in the same frame.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["push_history", "history_prediction", "orientation_prediction", "fusion_weights",
           "fuse", "velocity_prediction", "band_samples"]

# The released footprint of a predicted point: lateral samples (m, left of the heading positive),
# their weight (1 - 0.5 k / K)(1 - 0.3 |offset| / 0.125), and the disk a weight stamps.
BAND_OFFSETS_M = (-0.15, -0.10, -0.05, 0.0, 0.05, 0.10)
BAND_HALF_WIDTH_M = 0.125
BAND_BIG_CELLS, BAND_SMALL_CELLS = 3.0, 1.0  # weight > 0.5: disk(3); 0.2 < weight <= 0.5: disk(1)


def push_history(hist_xy, hist_valid, xy, valid):
    """Append the newest positions: hist_xy [N, n, 2], hist_valid bool[N, n] (oldest first)."""
    hist_xy = jnp.concatenate([hist_xy[:, 1:], xy[:, None]], axis=1)
    hist_valid = jnp.concatenate([hist_valid[:, 1:], valid[:, None]], axis=1)
    return hist_xy, hist_valid


def history_prediction(hist_xy, hist_valid, horizon: int):
    """Least-squares line x(t), y(t) over the valid history, evaluated at t + k, k = 1..horizon.

    hist_xy [N, n, 2] oldest first, the newest at time index n - 1. Returns (pred [N, K, 2],
    ok bool[N]: at least 2 valid points). Equals ``numpy.polyfit(t, x, 1)`` on the valid points;
    a human seen once is predicted standing at that point.
    """
    n = hist_xy.shape[1]
    t = jnp.arange(n, dtype=jnp.float32)
    w = hist_valid.astype(jnp.float32)  # [N, n]
    cnt = w.sum(1)
    tm = (w * t).sum(1) / jnp.maximum(cnt, 1.0)
    pm = (w[..., None] * hist_xy).sum(1) / jnp.maximum(cnt, 1.0)[:, None]
    dt = (t[None] - tm[:, None]) * w
    var = (dt * dt).sum(1)
    cov = (dt[..., None] * (hist_xy - pm[:, None])).sum(1)
    slope = cov / jnp.maximum(var, 1e-9)[:, None]
    slope = jnp.where((var > 1e-9)[:, None], slope, 0.0)
    tk = (n - 1) + jnp.arange(1, horizon + 1, dtype=jnp.float32)
    pred = pm[:, None] + slope[:, None] * (tk[None, :, None] - tm[:, None, None])
    return pred, cnt >= 2


def orientation_prediction(xy, heading, d_step, horizon: int):
    """p_t + k d_step (cos theta, sin theta), k = 1..horizon: [N, K, 2]."""
    k = jnp.arange(1, horizon + 1, dtype=jnp.float32)
    d = jnp.stack([jnp.cos(heading), jnp.sin(heading)], -1)  # [N, 2]
    return xy[:, None] + (k[None, :, None] * d_step) * d[:, None]


def fusion_weights(w_base, alpha, horizon: int, points=None):
    """w_hist_k = w_base alpha^k and w_orient_k = 1 - w_hist_k, k = 1..horizon.

    With ``points`` (the released code blends only the first 3): w_hist_k = 0 for k > points,
    so those points follow the orientation prediction alone."""
    k = jnp.arange(1, horizon + 1, dtype=jnp.float32)
    wh = w_base * alpha ** k
    if points is not None:
        wh = jnp.where(k <= points, wh, 0.0)
    return wh, 1.0 - wh


def fuse(p_hist, hist_ok, p_orient, w_base, alpha, points=None):
    """Fused trajectory [N, K, 2]; humans without enough history use orientation alone."""
    wh, wo = fusion_weights(w_base, alpha, p_hist.shape[1], points)
    fused = wh[None, :, None] * p_hist + wo[None, :, None] * p_orient
    return jnp.where(hist_ok[:, None, None], fused, p_orient)


def velocity_prediction(hist_xy, hist_valid, lag_decay, scale, damping, horizon: int):
    """Damped constant velocity from a smoothed velocity estimate (the project's zero-shot predictor).

    v = sum_j w_j (p_t - p_{t-j}) / j over the valid lags j >= 1, w_j proportional to
    lag_decay^(j-1) (0: the last step alone, the constant-velocity model); then
    p_{t+k} = p_t + scale * v * sum_{i<k} damping^i. ``scale`` = 1 and ``damping`` = 1 with
    ``lag_decay`` = 0 is exactly the constant-velocity model. Anchored at the newest position, so it
    never lags it the way the least-squares line does. hist_xy [N, n, 2] oldest first (newest at
    n - 1); returns (pred [N, K, 2], ok bool[N]: the newest and at least one earlier point valid).
    """
    n = hist_xy.shape[1]
    j = jnp.arange(1, n, dtype=jnp.float32)  # lags 1 .. n-1
    p_t = hist_xy[:, -1]
    past = hist_xy[:, -2::-1]  # [N, n-1, 2]: p_{t-1}, p_{t-2}, ...
    ok_j = hist_valid[:, -2::-1] & hist_valid[:, -1:]
    w = jnp.where(ok_j, lag_decay ** (j - 1.0)[None], 0.0)
    wsum = w.sum(1)
    v = (w[..., None] * (p_t[:, None] - past) / j[None, :, None]).sum(1) / jnp.maximum(wsum, 1e-12)[:, None]
    ok = wsum > 0
    v = jnp.where(ok[:, None], v, 0.0)
    i = jnp.arange(horizon, dtype=jnp.float32)
    reach = jnp.cumsum(damping ** i)  # [K]: 1, 1 + d, 1 + d + d^2, ...
    pred = p_t[:, None] + scale * reach[None, :, None] * v[:, None]
    return pred, ok


def band_samples(pred, heading, horizon_steps: int):
    """The released program's footprint of predicted points: per point k = 1..K of pred
    [N, K, 2] (m), lateral samples at ``BAND_OFFSETS_M`` across the heading [N] (rad).

    Returns centres [N, K, S, 2] (m), radii [N, K, S] (cells: ``BAND_BIG_CELLS`` where the weight
    exceeds 0.5, ``BAND_SMALL_CELLS`` where it is in (0.2, 0.5], -1 = none). ``horizon_steps`` is
    the K of the weight's (1 - 0.5 k / K) term.
    """
    off = jnp.asarray(BAND_OFFSETS_M, jnp.float32)  # [S]
    k = jnp.arange(1, pred.shape[1] + 1, dtype=jnp.float32)
    w = (1.0 - 0.5 * k / horizon_steps)[:, None] * (1.0 - 0.3 * jnp.abs(off) / BAND_HALF_WIDTH_M)[None]  # [K, S]
    normal = jnp.stack([-jnp.sin(heading), jnp.cos(heading)], -1)  # [N, 2], left of the heading
    centres = pred[:, :, None] + off[None, None, :, None] * normal[:, None, None]
    radii = jnp.where(w > 0.5, BAND_BIG_CELLS, jnp.where(w > 0.2, BAND_SMALL_CELLS, -1.0))
    return centres, jnp.broadcast_to(radii[None], centres.shape[:3])
