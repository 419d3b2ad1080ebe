"""Dynamic human obstacles with temporal decay [paper eqs. 14-15], in a layer of their own.

The layer stores, per global-map cell, the last step at which it is still active
(``expire``, int16[M, M] when episodes are short enough, else int32; -1 = never): a disk stamped at step t_create stays until
t - t_create > T_decay. Walls live in the static map and are never touched here (the
released code clears expired disks in the static map and so erases walls).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from sncore.batching import per_grid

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
    through step t + T_decay. centres [P, 2], radii [P] (at most max_r), mask bool[P], t_decay a
    scalar or [P] (each disk its own life, steps). Returns the new layer.

    The scatter takes the maximum, so its order does not matter: only the disks that are on are scattered (packed to the front, ``_CHUNK`` at a time), over the
    offsets (nearest first, ``_OFF_CHUNK`` at a time) that the largest of their radii can reach
    (one episode after another under ``vmap``). Cells and values are those of scattering every
    disk over the max_r table.
    """
    mr = int(max_r)
    fn = per_grid(lambda e, c, r, m, t_, td: _stamp(e, c, r, m, t_, td, mr), _sequential_stamp(mr))
    return fn(expire, jnp.asarray(centres, jnp.float32), jnp.asarray(radii, jnp.float32), jnp.asarray(mask, bool),
              jnp.asarray(t), jnp.broadcast_to(jnp.asarray(t_decay, jnp.float32), jnp.shape(mask)))


_CHUNK = 16  # disks scattered per loop step
_OFF_CHUNK = 32  # offsets scattered per loop step


@functools.lru_cache(maxsize=16)
def _offsets_by_distance(max_r: int):
    """``disk_offsets(max_r)`` nearest first, padded to a multiple of _OFF_CHUNK (dist inf)."""
    dr, dc, dist = disk_offsets(max_r)
    o = np.argsort(dist, kind="stable")
    pad = -len(o) % _OFF_CHUNK
    return (np.concatenate([dr[o], np.zeros(pad, np.int32)]), np.concatenate([dc[o], np.zeros(pad, np.int32)]),
            np.concatenate([dist[o], np.full(pad, np.inf, np.float32)]))


def _stamp(expire, centres, radii, mask, t, t_decay, max_r: int):
    M = expire.shape[0]
    P = centres.shape[0]
    until = (t + jnp.round(t_decay)).astype(jnp.int32).astype(expire.dtype)  # [P]
    on = mask & (radii >= 0)  # a NaN or negative radius covers no cell
    n_on = jnp.sum(on.astype(jnp.int32))
    order = jnp.argsort(~on, stable=True)  # the disks that are on first
    pad = -P % _CHUNK
    c0 = jnp.concatenate([jnp.round(centres[order]).astype(jnp.int32), jnp.zeros((pad, 2), jnp.int32)])
    rad = jnp.concatenate([radii[order], jnp.full((pad,), -1.0, jnp.float32)])
    upto = jnp.concatenate([until[order], jnp.full((pad,), -1, expire.dtype)])
    dr, dc, dist = (jnp.asarray(a) for a in _offsets_by_distance(max_r))
    # the offsets within the largest radius that is on come first
    n_off = jnp.sum(dist <= jnp.max(jnp.where(on, radii, -1.0)))

    def chunk(kd, ko, layer):
        cc = jax.lax.dynamic_slice_in_dim(c0, kd * _CHUNK, _CHUNK)
        rr = jax.lax.dynamic_slice_in_dim(rad, kd * _CHUNK, _CHUNK)
        uu = jax.lax.dynamic_slice_in_dim(upto, kd * _CHUNK, _CHUNK)
        odr, odc, od = (jax.lax.dynamic_slice_in_dim(a, ko * _OFF_CHUNK, _OFF_CHUNK) for a in (dr, dc, dist))
        live = (kd * _CHUNK + jnp.arange(_CHUNK)) < n_on
        r = cc[:, 1, None] + odr[None]
        c = cc[:, 0, None] + odc[None]
        ok = live[:, None] & (od[None] <= rr[:, None]) & (r >= 0) & (r < M) & (c >= 0) & (c < M)
        val = jnp.where(ok, uu[:, None], jnp.asarray(-1, layer.dtype))
        return layer.at[jnp.clip(r, 0, M - 1), jnp.clip(c, 0, M - 1)].max(val)

    n_off_chunks = -(-n_off // _OFF_CHUNK)
    return jax.lax.fori_loop(0, -(-n_on // _CHUNK), lambda kd, layer: jax.lax.fori_loop(
        0, n_off_chunks, lambda ko, l2: chunk(kd, ko, l2), layer), expire)


@functools.lru_cache(maxsize=16)
def _sequential_stamp(max_r: int):
    return jax.custom_batching.sequential_vmap(
        lambda e, c, r, m, t, td: _stamp(e, c, r, m, t, td, max_r))


def active(expire, t):
    """bool mask of cells whose disk is still alive at step t."""
    return expire >= t
