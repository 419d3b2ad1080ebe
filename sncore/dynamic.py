"""Dynamic human obstacles with temporal decay [paper eqs. 14-15], in a layer of their own.

The layer stores, per global-map cell, the last step at which it is still active
(``expire``, int16[M, M] when episodes are short enough, else int32; -1 = never): a disk stamped at step t_create stays until
t - t_create > T_decay. Walls live in the static map and are never touched here (the
released code clears expired disks in the static map and so erases walls).
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

__all__ = ["empty_layer", "stamp_disks", "active", "disk_offsets"]


@functools.lru_cache(maxsize=16)
def disk_offsets(max_r: int):
    """Static (dr, dc, dist) of every cell within max_r cells of the centre."""
    d = np.arange(-max_r, max_r + 1)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    keep = dr * dr + dc * dc <= max_r * max_r
    return dr[keep].astype(np.int32), dc[keep].astype(np.int32), np.hypot(dr[keep], dc[keep]).astype(np.float32)


INT16_STEPS = 32767 - 1001  # longest episode an int16 layer holds (t + T_decay, T_decay <= 1000)


def layer_dtype(max_steps: int):
    """int16 for episodes of at most ``INT16_STEPS`` steps (half the bytes of the largest array of
    the policy state, which is read, stamped and carried every step), else int32."""
    return jnp.int16 if max_steps <= INT16_STEPS else jnp.int32


def empty_layer(m: int, dtype=jnp.int32):
    return jnp.full((m, m), -1, dtype)


def stamp_disks(expire, centres, radii, mask, t, t_decay, max_r: int):
    """Stamp disks: cells within radii[p] (cells) of centres[p] (col, row cells) become active
    through step t + T_decay. centres [P, 2], radii [P], mask bool[P]. Returns the new layer."""
    M = expire.shape[0]
    dr, dc, dist = (jnp.asarray(a) for a in disk_offsets(max_r))
    c0 = jnp.round(centres).astype(jnp.int32)
    r = c0[:, 1, None] + dr[None]
    c = c0[:, 0, None] + dc[None]
    ok = mask[:, None] & (dist[None] <= radii[:, None]) & (r >= 0) & (r < M) & (c >= 0) & (c < M)
    until = (t + jnp.round(t_decay)).astype(jnp.int32)
    val = jnp.where(ok, until, -1).astype(expire.dtype)
    return expire.at[jnp.clip(r, 0, M - 1), jnp.clip(c, 0, M - 1)].max(val)


def active(expire, t):
    """bool mask of cells whose disk is still alive at step t."""
    return expire >= t
