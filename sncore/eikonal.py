"""Iterative Eikonal solver: parallel fast sweeping over anti-diagonals.

Solves |grad D| = 1 on a regular grid with unit cell size, first-order Godunov
upwind discretisation (the same discrete system as ``skfmm.distance(order=1)``).

Method (Detrixhe, Gibou & Min 2013): a Gauss-Seidel sweep in direction (si, sj)
visits cells so that the upwind neighbours of a cell are done first; within one
sweep all cells of an anti-diagonal are independent, so a sweep is a
``lax.scan`` over the H + W - 1 diagonals of a sheared copy of the grid. One
round is the four sweep directions; rounds repeat in a ``lax.while_loop`` until
the largest update falls below ``tol`` or ``max_rounds`` is reached. A field that
no update can change any more (tested in one vectorised pass) ends the loop
early: the sweeps that would only confirm it are skipped, with the same result.
On the 2-core CPU a sweep costs about half a microsecond per anti-diagonal of
192 cells (the loop body's kernels, more than its arithmetic), so the rounds and
the diagonals set the time.

Units: distances are in cells. Cells that are blocked or cannot be reached hold
``UNREACHABLE`` (a large finite value, never inf, so that the upwind update
never computes inf - inf).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh, PartitionSpec

from sncore.batching import parallel_vmap, per_grid

__all__ = [
    "UNREACHABLE",
    "distance_field",
    "distance_field_batch",
    "distance_field_warm",
    "parallel_vmap",
]

#: Value of blocked and unreachable cells (cells). Reachable distances are far below it.
UNREACHABLE = 1.0e6
_REACH_LIMIT = 0.5 * UNREACHABLE  # anything above is "unreachable"

DEFAULT_MAX_ROUNDS = 64
DEFAULT_TOL = 1e-4


def _orient(x, d: int):
    """Flip a [H, W] grid so that sweep direction d becomes the (+i, +j) sweep (self-inverse)."""
    if d & 1:
        x = jnp.flip(x, 0)
    if d & 2:
        x = jnp.flip(x, 1)
    return x


def _shear(x, pad_value):
    """[H, W] -> [L, H], L = H + W - 1: row c holds anti-diagonal i + j = c (x[i, c - i]).

    Pad each row with H values, then read the flat buffer with row stride L:
    a contiguous reshape instead of a gather (positions off the grid get pad_value).
    """
    h, w = x.shape
    L = h + w - 1
    p = jnp.concatenate([x, jnp.full((h, h), pad_value, x.dtype)], axis=1)
    return p.ravel()[: h * L].reshape(h, L).T


def _unshear(s, w: int):
    """Inverse of ``_shear``: [L, H] -> [H, W], x[i, j] = s[i + j, i]."""
    L, h = s.shape
    t = s.T.ravel()
    t = jnp.concatenate([t, jnp.zeros((h,), s.dtype)])
    return t.reshape(h, L + 1)[:, :w]


def _godunov(a, b):
    """First-order upwind update from the smaller vertical (a) and horizontal (b) neighbours."""
    lo = jnp.minimum(a, b)
    diff = a - b
    two = 0.5 * (a + b + jnp.sqrt(jnp.maximum(2.0 - diff * diff, 0.0)))
    return jnp.where(jnp.abs(diff) >= 1.0, lo + 1.0, two)


def _sweep(sheared, floor, reverse: bool):
    """One Gauss-Seidel sweep over sheared rows (anti-diagonals), upwind first.

    sheared: float32[L, H] current values (row c = cells (i, c - i));
    floor: float32[L, H], UNREACHABLE where blocked or off the grid, else 0.
    Forward (direction +i, +j): row c's upwind neighbours (i-1, j), (i, j-1)
    are on row c-1, already updated (the scan carry); its downwind ones on row
    c+1 (old). Reverse (-i, -j): the mirror image, scanning rows backwards.
    Source cells hold 0 and stay 0 (min with a non-negative update), so they
    need no mask of their own.
    The neighbours one index along a row come shifted already: the old rows' shift is
    made once for the whole grid, the done row's is carried from the step that made it.
    Shifting inside the loop body (a concatenate in the fused update) kept XLA:CPU from
    vectorising it: 2-3x slower, the same values bit for bit.
    """
    big = jnp.full((1, sheared.shape[1]), UNREACHABLE, sheared.dtype)
    pad = big[0, :1]
    col = jnp.full((sheared.shape[0], 1), UNREACHABLE, sheared.dtype)
    if reverse:
        other = jnp.concatenate([big, sheared[:-1]], axis=0)  # row c-1, old
        other_s = jnp.concatenate([col, other[:, :-1]], axis=1)  # its (i-1, j) neighbours
    else:
        other = jnp.concatenate([sheared[1:], big], axis=0)  # row c+1, old
        other_s = jnp.concatenate([other[:, 1:], col], axis=1)  # its (i+1, j) neighbours

    def shift(row):  # the done row's neighbours along the row, as the next step reads them
        return jnp.concatenate([row[1:], pad]) if reverse else jnp.concatenate([pad, row[:-1]])

    def body(carry, row):
        done, done_s = carry  # done_s: (i+1, j) of the done row (reverse), (i-1, j) (forward)
        cur, old, old_s, fl = row
        a = jnp.minimum(done_s, old_s)
        b = jnp.minimum(done, old)
        new = lax.optimization_barrier(jnp.maximum(fl, jnp.minimum(cur, _godunov(a, b))))
        return (new, shift(new)), new

    _, out = lax.scan(body, (big[0], big[0]), (sheared, other, other_s, floor), reverse=reverse)
    return out


def is_fixed_point(u, floor):
    """True when no cell of u [H, W] would change under the sweep update (the same expression
    as in ``_sweep``, with every neighbour at its value in u; off the grid is UNREACHABLE)."""
    h, w = u.shape
    pad_r = jnp.full((1, w), UNREACHABLE, u.dtype)
    pad_c = jnp.full((h, 1), UNREACHABLE, u.dtype)
    a = jnp.minimum(jnp.concatenate([pad_r, u[:-1]], 0), jnp.concatenate([u[1:], pad_r], 0))
    b = jnp.minimum(jnp.concatenate([pad_c, u[:, :-1]], 1), jnp.concatenate([u[:, 1:], pad_c], 1))
    return jnp.all(jnp.maximum(floor, jnp.minimum(u, _godunov(a, b))) == u)


def sweep_solve(free, source, init, changed, max_rounds: int, tol: float, skip_fixed: bool = True):
    """Sweep from ``init`` (an upper bound on the solution) until converged.

    free, source: bool[H, W]; init: float32[H, W]; changed: bool scalar, False
    means ``init`` is already the solution (zero sweeps).
    The four sweep directions come in two pairs that share one shear: (+i, +j)
    then (-i, -j) on anti-diagonals i + j, and (+i, -j) then (-i, +j) on the
    j-flipped grid; the reverse sweep scans the same layout backwards. The solve
    stops once both pairs in a row changed no cell by more than ``tol``, or after
    ``max_rounds`` rounds (four sweeps each). With ``skip_fixed`` the sweeps that could
    not change a cell are not run (same field and rounds).
    Returns (field float32[H, W], rounds int32, half rounds rounded up).
    """
    h, w = free.shape
    src = source & free
    u0 = jnp.where(src, 0.0, jnp.where(free, init, UNREACHABLE)).astype(jnp.float32)
    # Barriers keep the shears out of the scan (measured about 2x).
    fwd = functools.partial(_sweep, reverse=False)
    rev = functools.partial(_sweep, reverse=True)
    barrier = lax.optimization_barrier

    def pair(d, fl):
        def run(u):
            s = barrier(_shear(_orient(u, d), UNREACHABLE))
            s = barrier(fwd(s, fl))
            s = barrier(rev(s, fl))
            return _orient(_unshear(s, w), d)

        return run

    def solve(u0):
        floor = jnp.where(free, 0.0, UNREACHABLE).astype(jnp.float32)
        branches = [pair(d, _shear(_orient(floor, d), UNREACHABLE)) for d in (0, 2)]

        def cond(carry):
            _, quiet, k, fixed, _ = carry
            return (quiet < 2) & (k < 2 * max_rounds) & ~fixed

        def body(carry):
            u, quiet, k, _, last = carry
            # Once u is a fixed point of the update, every later sweep returns it unchanged (bit
            # for bit: each cell sees unchanged neighbours), so the pairs that would only confirm
            # convergence are skipped; the count of pairs is kept as if they had run. Tested
            # only after a pair that reached no new cell (before, u is rarely converged).
            fixed = lax.cond(skip_fixed & (last < _REACH_LIMIT), lambda v: is_fixed_point(v, floor),
                             lambda v: jnp.bool_(False), u)
            new = lax.cond(fixed, lambda v: v, lambda v: lax.switch(k % 2, branches, v), u)
            change = jnp.max(jnp.abs(new - u))
            k_next = jnp.where(fixed, jnp.minimum(k + 2 - quiet, 2 * max_rounds), k + 1)
            return new, jnp.where(change > tol, 0, quiet + 1), k_next, fixed, change

        init = (u0, jnp.int32(0), jnp.int32(0), jnp.bool_(False), jnp.float32(UNREACHABLE))
        u, _, pairs, _, _ = lax.while_loop(cond, body, init)
        return u, (pairs + 1) // 2

    # A real branch (grids are solved one at a time, also under vmap): an unchanged or
    # disabled solve skips the setup as well as the sweeps.
    return lax.cond(changed, solve, lambda u: (u, jnp.int32(0)), u0)


def _single(free, source, max_rounds, tol, enabled=True):
    init = jnp.full(free.shape, UNREACHABLE, jnp.float32)
    return sweep_solve(free, source, init, jnp.asarray(enabled, bool), max_rounds, tol)


@functools.lru_cache(maxsize=32)
def _sequential_single(max_rounds: int, tol: float):
    # Under vmap, solve grid by grid (lax.map): one grid's working set stays in
    # cache and each grid stops at its own round count (about 6x faster on CPU).
    return jax.custom_batching.sequential_vmap(
        lambda f, s, e: _single(f, s, max_rounds, tol, e)
    )


def distance_field(free, source, *, max_rounds: int = DEFAULT_MAX_ROUNDS,
                   tol: float = DEFAULT_TOL, return_rounds: bool = False, enabled=True):
    """Geodesic distance (cells) from ``source`` through ``free`` cells.

    Args:
      free: bool[H, W], True = traversable.
      source: bool[H, W], zero-distance cells (only those that are also free count).
      max_rounds: cap on sweep rounds (4 sweeps each); open maps need 2-3,
        mazes about one per turn of the longest path.
      tol: stop when the largest change in a round is below this (cells).
      return_rounds: also return the number of rounds used (int32).
      enabled: traced bool; False skips the sweeps (all cells but the sources read
        UNREACHABLE) at almost no cost, also per grid under vmap: a solve that only
        some episodes of a batch need costs only those episodes.

    Returns:
      float32[H, W] distances in cells; blocked or unreachable cells hold
      ``UNREACHABLE``. Jit- and vmap-able; under ``jax.vmap`` grids are solved
      one after another (``sequential_vmap``), which is the fast layout on CPU.
    """
    free = jnp.asarray(free, bool)
    source = jnp.asarray(source, bool)
    _check_shapes(free, source)
    enabled = jnp.broadcast_to(jnp.asarray(enabled, bool), free.shape[:-2])
    mr, tl = int(max_rounds), float(tol)
    fn = per_grid(lambda f, s, e: _single(f, s, mr, tl, e), _sequential_single(mr, tl))
    u, rounds = fn(free, source, enabled)
    return (u, rounds) if return_rounds else u


def _check_shapes(free, source):
    if free.ndim < 2 or free.shape != source.shape:
        raise ValueError(
            f"free and source must be bool[..., H, W] of one shape; got {free.shape} and {source.shape}"
        )
    if free.shape[-1] < 1 or free.shape[-2] < 1:
        raise ValueError(f"free must have H >= 1 and W >= 1; got {free.shape}")


def distance_field_warm(free, source, prev_field, prev_free, prev_source, *,
                        max_rounds: int = DEFAULT_MAX_ROUNDS, tol: float = DEFAULT_TOL,
                        return_rounds: bool = False):
    """Re-solve after the map changed, starting from the previous solution; exact.

    The previous field is an upper bound on the new one only where no newly
    blocked (or no longer source) cell lies on its upwind dependency chain. Let
    t be the smallest previous value over such cells: values below t depend only
    on smaller values, so they stay valid; the rest restart at ``UNREACHABLE``.
    Sweeping from an upper bound converges to the exact solution. An unchanged
    map takes zero rounds.

    Args:
      free, source: bool[H, W], the new map and sources.
      prev_field: float32[H, W], ``distance_field(prev_free, prev_source)``.
      prev_free, prev_source: bool[H, W], the map and sources it was solved on.
    Returns: as ``distance_field``.
    """
    free = jnp.asarray(free, bool)
    source = jnp.asarray(source, bool)
    prev_free = jnp.asarray(prev_free, bool)
    prev_source = jnp.asarray(prev_source, bool)
    _check_shapes(free, source)
    _check_shapes(prev_free, prev_source)
    mr, tl = int(max_rounds), float(tol)
    fn = per_grid(lambda f, s, pf, pfr, ps: _warm(f, s, pf, pfr, ps, mr, tl), _sequential_warm(mr, tl))
    u, rounds = fn(free, source, jnp.asarray(prev_field, jnp.float32), prev_free, prev_source)
    return (u, rounds) if return_rounds else u


def _warm(free, source, prev_field, prev_free, prev_source, max_rounds, tol):
    src = source & free
    prev_src = prev_source & prev_free
    worse = (prev_free & ~free) | (prev_src & ~src)  # cells whose loss can raise distances
    t = jnp.min(jnp.where(worse, prev_field, jnp.inf))
    init = jnp.where(prev_field < t, prev_field, UNREACHABLE)
    changed = jnp.any(free != prev_free) | jnp.any(src != prev_src)
    return sweep_solve(free, source, init, changed, max_rounds, tol)


@functools.lru_cache(maxsize=32)
def _sequential_warm(max_rounds: int, tol: float):
    return jax.custom_batching.sequential_vmap(
        lambda f, s, pf, pfr, ps: _warm(f, s, pf, pfr, ps, max_rounds, tol)
    )


def distance_field_batch(free, source, *, max_rounds: int = DEFAULT_MAX_ROUNDS,
                         tol: float = DEFAULT_TOL, devices=None, parallel: bool | None = None):
    """Batched ``distance_field`` for bool[B, H, W] inputs -> float32[B, H, W].

    The batch is split across the available devices (on CPU, start Python with
    ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` to use both cores;
    ``snmap`` does this itself) and each device solves its grids one by one.
    B need not divide evenly: the batch is padded with empty grids. ``parallel``: the grids of a
    device are solved together (natively batched loops, the layout for GPUs; default off on CPU).
    """
    free = jnp.asarray(free, bool)
    source = jnp.asarray(source, bool)
    _check_shapes(free, source)
    if free.ndim != 3:
        raise ValueError(f"free must be bool[B, H, W]; got shape {free.shape}")
    devices = tuple(jax.local_devices() if devices is None else devices)
    parallel = (jax.default_backend() != "cpu") if parallel is None else bool(parallel)
    return _batch_fn(int(max_rounds), float(tol), devices, parallel)(free, source)


@functools.lru_cache(maxsize=32)
def _batch_fn(max_rounds: int, tol: float, devices: tuple, parallel: bool = False):
    single = (lambda f, s, e: _single(f, s, max_rounds, tol, e)) if parallel else _sequential_single(max_rounds, tol)
    per_device = jax.vmap(lambda f, s: single(f, s, jnp.bool_(True))[0])
    n = len(devices)
    if n == 1:
        return jax.jit(per_device)
    mesh = Mesh(np.array(devices), ("b",))
    sharded = jax.shard_map(per_device, mesh=mesh, in_specs=(PartitionSpec("b"), PartitionSpec("b")),
                            out_specs=PartitionSpec("b"), check_vma=False)

    @jax.jit
    def run(free, source):
        b = free.shape[0]
        pad = (-b) % n
        if pad:
            free = jnp.concatenate([free, jnp.zeros((pad,) + free.shape[1:], bool)])
            source = jnp.concatenate([source, jnp.zeros((pad,) + source.shape[1:], bool)])
        return sharded(free, source)[:b]

    return run


def reachable(field):
    """bool mask of cells with a finite distance (field below UNREACHABLE / 2)."""
    return field < _REACH_LIMIT
