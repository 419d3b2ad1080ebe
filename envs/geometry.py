"""Clearance fields and disk-vs-grid tests on height grids (metres; cell (r, c) at (c res, r res))."""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["clearance", "cell_of", "disk_clear", "random_cell", "norm2", "dot2", "mul_exact_terms", "axis_offset"]


def _split(x):
    """x as hi + lo (float32), each with at most 12 significant bits, so that every product of
    two halves is exact."""
    hi = jax.lax.bitcast_convert_type(jax.lax.bitcast_convert_type(x, jnp.uint32) & jnp.uint32(0xFFFFF000),
                                      jnp.float32)
    return hi, x - hi


def dot2(a, b):
    """a . b over the last axis (length 2), the same bits in every compiled program.

    XLA:CPU fuses a multiply and an add into one FMA, and which product of a0 b0 + a1 b1 it keeps
    unrounded depends on how the surrounding loop is emitted: a plain norm or dot then changes in
    the last bit with the slots per device (measured: a human's closest distance 0.7505692 against
    0.7505693). Here every product is of 12-bit halves and so exact: fused or not, each add rounds
    the same exact terms, in a fixed order."""
    return mul_exact_terms(a[..., 0], b[..., 0]) + mul_exact_terms(a[..., 1], b[..., 1])


def mul_exact_terms(a, b):
    """a * b (elementwise) as the rounded sum of four exact products (dot2): the same bits
    whether or not XLA fuses it into a following add."""
    ah, al = _split(jnp.asarray(a, jnp.float32))
    bh, bl = _split(jnp.asarray(b, jnp.float32))
    return ah * bh + ((ah * bl + al * bh) + al * bl)


def norm2(v):
    """Euclidean length over the last axis (length 2) of v [..., 2], layout-independent (dot2)."""
    return jnp.sqrt(dot2(v, v))


def axis_offset(p, centre, heading, half: float):
    """p - (the nearest point of a body's axis) [..., 2] (m): the axis is the segment of half
    length ``half`` (m, static) through ``centre`` [2] along ``heading`` (rad), so that a capsule
    of radius r around it holds p when the offset is shorter than r. half 0: p - centre."""
    rel = p - centre
    if half > 0:
        u = jnp.stack([jnp.cos(heading), jnp.sin(heading)])
        t = jnp.clip(dot2(rel, u), -half, half)
        rel = rel - mul_exact_terms(t[..., None], u)
    return rel


def wrap_angle(a):
    """Angle(s) in radians wrapped to [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def clearance(occ, res: float, cap_cells: int = 24):
    """Exact Euclidean distance (m) from each cell centre to the nearest occupied cell centre.

    occ: bool[H, W]. Distances are capped at ``cap_cells`` cells (beyond that they read
    cap). Two exact passes of shifted minima: along rows, then combining rows. Each pass is a
    rolled loop over the shift k (an unrolled one compiled 2 s more into every program that draws
    an episode); every intermediate is a small integer, exact in float32, so the result does not
    depend on how the passes are written.
    """
    H, W = occ.shape
    cap = cap_cells
    big = float(cap + 1)
    occ_p = jnp.pad(occ, ((0, 0), (cap, cap)))  # free beyond the edges, as before

    def along_row(k, g):  # an occupied cell k to the left or right: at most k
        left = jax.lax.dynamic_slice(occ_p, (0, cap - k), (H, W))
        right = jax.lax.dynamic_slice(occ_p, (0, cap + k), (H, W))
        return jnp.where(left | right, jnp.minimum(g, k.astype(jnp.float32)), g)

    g = jax.lax.fori_loop(1, cap + 1, along_row, jnp.where(occ, 0.0, big))
    gp = jnp.pad(g, ((cap, cap), (0, 0)), constant_values=big)

    def across_rows(k, d2):
        up = jax.lax.dynamic_slice(gp, (cap - k, 0), (H, W))
        dn = jax.lax.dynamic_slice(gp, (cap + k, 0), (H, W))
        kf = k.astype(jnp.float32)
        return jnp.minimum(d2, jnp.minimum(up, dn) ** 2 + kf * kf)

    d2 = jax.lax.fori_loop(1, cap + 1, across_rows, g * g)
    return jnp.minimum(jnp.sqrt(d2), float(cap)) * res


def cell_of(xy, res: float, shape):
    """Nearest cell (row, col) of world positions xy[..., 2], clipped to the grid."""
    c = jnp.clip(jnp.round(xy[..., 0] / res).astype(jnp.int32), 0, shape[1] - 1)
    r = jnp.clip(jnp.round(xy[..., 1] / res).astype(jnp.int32), 0, shape[0] - 1)
    return r, c


def disk_clear(clear_m, res: float, xy, radius: float):
    """True where a disk of ``radius`` (m) at xy[..., 2] overlaps no occupied cell (conservative).

    The disk centre lies within res/sqrt(2) of its nearest cell centre, and an occupied cell's
    square within res/sqrt(2) of its centre, so clearance - sqrt(2) res >= radius suffices.
    Positions off the grid are never clear.
    """
    H, W = clear_m.shape
    r, c = cell_of(xy, res, clear_m.shape)
    inside = (xy[..., 0] >= 0) & (xy[..., 1] >= 0) & (xy[..., 0] <= (W - 1) * res) & (xy[..., 1] <= (H - 1) * res)
    return inside & (clear_m[r, c] - 1.4143 * res >= radius)


def random_cell(key, mask):
    """A uniformly random True cell of bool[H, W] mask as (row, col, ok)."""
    import jax

    u = jax.random.uniform(key, mask.shape)
    flat = jnp.argmax(jnp.where(mask, u, -1.0).ravel())
    return flat // mask.shape[1], flat % mask.shape[1], jnp.any(mask)
