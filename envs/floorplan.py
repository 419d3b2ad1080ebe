"""Procedural indoor floor plans as height grids, generated in JAX from a key, and map files.

A plan is float32[H, W] heights in metres (0 = floor, walls ``wall_height_m``, furniture
0.4-1.0 m), 5 cm cells by default, row = y. Two families:

- ``apartments``: a 3 x 3 grid of rooms (jittered walls, some missing: open plan) with a
  0.9 m door in every wall piece, furniture in the rooms, never in front of a door.
- ``buildings``: a long corridor across the plan with rooms on both sides, each with a door
  to the corridor, some walls between rooms missing (halls), and doors between rooms.
"""

from __future__ import annotations

import pathlib

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["generate", "load_map_file"]

_T = 2  # wall thickness in cells (0.10 m at 5 cm)


def _band(coord, lo, width):
    return (coord >= lo) & (coord < lo + width)


def _furnish(key, heights, door_zone, cfg, n):
    """Add up to cfg.furniture boxes (0.4-1.2 m x 0.4-1.0 m, 0.4-1.0 m tall) away from doors."""
    res = cfg.resolution_m
    yy, xx = jnp.mgrid[:n, :n]

    def one(h, k):
        k1, k2, k3, k4 = jax.random.split(k, 4)
        size = jax.random.uniform(k1, (2,), minval=jnp.array([0.4, 0.4]), maxval=jnp.array([1.2, 1.0])) / res
        size = jnp.where(jax.random.bernoulli(k4), size, size[::-1])
        c = jax.random.uniform(k2, (2,), minval=2 * _T + size / 2, maxval=n - 2 * _T - size / 2)
        box = (jnp.abs(yy - c[0]) < size[0] / 2) & (jnp.abs(xx - c[1]) < size[1] / 2)
        ok = ~jnp.any(box & door_zone)
        top = jax.random.uniform(k3, (), minval=0.4, maxval=1.0)
        return jnp.where(box & ok, jnp.maximum(h, top), h), None

    keys = jax.random.split(key, max(cfg.furniture, 1))[: cfg.furniture]
    if cfg.furniture:
        heights, _ = jax.lax.scan(one, heights, keys)
    return heights


def _wall_piece(across, along, pos, lo, hi, u, door, margin, res):
    """A wall _T cells thick at ``across`` = pos, spanning ``along`` in [lo, hi), with a door
    gap centred at a fraction u of the span (kept ``margin`` from its ends). Returns
    (wall cells, door zone: 0.8 m either side of the wall, one door width along it)."""
    piece = _band(across, pos, _T) & (along >= lo) & (along < hi)
    dc = lo + margin + u * jnp.maximum(hi - lo - 2 * margin, 0.0)
    gap = jnp.abs(along - dc) < door / 2
    zone = (jnp.abs(along - dc) < door) & (jnp.abs(across - pos) < 0.8 / res)
    return piece & ~gap, zone


def _apartments(key, cfg, n):
    res = cfg.resolution_m
    door = cfg.door_m / res
    yy, xx = jnp.mgrid[:n, :n]
    kv, kh, kdv, kdh, kov, koh, kf = jax.random.split(key, 7)
    jit = 0.1 * n
    base = jnp.array([n / 3, 2 * n / 3])
    xv = jnp.round(base + jax.random.uniform(kv, (2,), minval=-jit, maxval=jit))  # vertical walls at x
    yh = jnp.round(base + jax.random.uniform(kh, (2,), minval=-jit, maxval=jit))  # horizontal walls at y
    edges_y = jnp.concatenate([jnp.zeros(1), yh, jnp.full(1, n)])
    edges_x = jnp.concatenate([jnp.zeros(1), xv, jnp.full(1, n)])
    wall = (xx < _T) | (xx >= n - _T) | (yy < _T) | (yy >= n - _T)
    door_zone = jnp.zeros((n, n), bool)
    keep_v = jax.random.bernoulli(kov, 0.85, (2, 3))  # wall piece k, segment s
    keep_h = jax.random.bernoulli(koh, 0.85, (2, 3))
    uv = jax.random.uniform(kdv, (2, 3))
    uh = jax.random.uniform(kdh, (2, 3))
    margin = door / 2 + 2 * _T + 2
    for k in range(2):
        for s in range(3):
            # vertical wall k between horizontal edges s and s+1; then the transposed case
            for across, along, pos, edges, u, keep in ((xx, yy, xv[k], edges_y, uv[k, s], keep_v[k, s]),
                                                        (yy, xx, yh[k], edges_x, uh[k, s], keep_h[k, s])):
                piece, zone = _wall_piece(across, along, pos, edges[s], edges[s + 1], u, door, margin, res)
                wall = wall | (piece & keep)
                door_zone = door_zone | zone
    heights = jnp.where(wall, cfg.wall_height_m, 0.0).astype(jnp.float32)
    return _furnish(kf, heights, door_zone | wall, cfg, n)


def _buildings(key, cfg, n):
    res = cfg.resolution_m
    door = cfg.door_m / res
    yy, xx = jnp.mgrid[:n, :n]
    kc, kw, kx, kd, ko, kh, kf, kdd = jax.random.split(key, 8)
    cw = jnp.round(jax.random.uniform(kw, (), minval=1.2, maxval=2.0) / res)  # corridor width
    c0 = jnp.round(n / 2 - cw / 2 + jax.random.uniform(kc, (), minval=-0.1 * n, maxval=0.1 * n))
    wall = (xx < _T) | (xx >= n - _T) | (yy < _T) | (yy >= n - _T)
    wall = wall | _band(yy, c0 - _T, _T) | _band(yy, c0 + cw, _T)
    door_zone = jnp.zeros((n, n), bool)
    m = 4  # room-wall candidates per side
    base = jnp.arange(1, m + 1) * n / (m + 1)
    margin = door / 2 + 2 * _T + 2
    for side in range(2):
        ks = jax.random.fold_in(kx, side)
        xs = jnp.round(base + jax.random.uniform(ks, (m,), minval=-0.06 * n, maxval=0.06 * n))
        hall = jax.random.bernoulli(jax.random.fold_in(kh, side), 0.25)
        keep = jax.random.bernoulli(jax.random.fold_in(ko, side), 0.8, (m,)) & ~hall
        rows = (yy < c0 - _T) if side == 0 else (yy >= c0 + cw + _T)
        edges = jnp.concatenate([jnp.zeros(1), xs, jnp.full(1, n)])
        ud = jax.random.uniform(jax.random.fold_in(kd, side), (m + 1,))
        udd = jax.random.uniform(jax.random.fold_in(kdd, side), (m,))
        inner_door = jax.random.bernoulli(jax.random.fold_in(kdd, side + 7), 0.5, (m,))
        wall_row = (c0 - _T) if side == 0 else (c0 + cw)
        span_lo = jnp.where(side == 0, 0.0, c0 + cw + _T)
        span_hi = jnp.where(side == 0, c0 - _T, float(n))
        for k in range(m):
            piece = _band(xx, xs[k], _T) & rows
            dc = span_lo + margin + udd[k] * jnp.maximum(span_hi - span_lo - 2 * margin, 0.0)
            gap = (jnp.abs(yy - dc) < door / 2) & inner_door[k]
            wall = wall | (piece & keep[k] & ~gap)
            door_zone = door_zone | ((jnp.abs(yy - dc) < door) & (jnp.abs(xx - xs[k]) < 0.8 / res) & inner_door[k])
        for s in range(m + 1):  # a door from each room to the corridor
            lo, hi = edges[s], edges[s + 1]
            dc = lo + margin + ud[s] * jnp.maximum(hi - lo - 2 * margin, 0.0)
            gap = (jnp.abs(xx - dc) < door / 2) & _band(yy, wall_row, _T)
            wall = wall & ~gap
            door_zone = door_zone | ((jnp.abs(xx - dc) < door) & (jnp.abs(yy - wall_row) < 0.8 / res))
    heights = jnp.where(wall, cfg.wall_height_m, 0.0).astype(jnp.float32)
    corridor = (yy >= c0) & (yy < c0 + cw)
    return _furnish(kf, heights, door_zone | wall | corridor, cfg, n)


def generate(key, cfg):
    """float32[n, n] heights (m) of a random plan of family ``cfg.scenario``; n = cfg.cells."""
    n = cfg.cells
    if cfg.scenario == "apartments":
        return _apartments(key, cfg, n)
    if cfg.scenario == "buildings":
        return _buildings(key, cfg, n)
    raise ValueError(f"scenario must be 'apartments' or 'buildings'; got {cfg.scenario!r}")


def load_map_file(path, resolution_m: float, wall_height_m: float = 2.5) -> np.ndarray:
    """Read a floor plan file into float32[H, W] heights (m).

    PNG (any mode): dark pixels (grey < 128) are walls. ``.npy``: a bool array, True = wall.
    Row 0 of the file is y = 0. Raises ValueError naming the problem for unreadable, empty
    or wall-only files and bad resolutions.
    """
    p = pathlib.Path(path)
    if not 0.02 <= resolution_m <= 0.2:
        raise ValueError(f"--map-resolution must be in [0.02, 0.2] m per cell; got {resolution_m}")
    if not p.is_file():
        raise ValueError(f"--map {path}: no such file")
    suffix = p.suffix.lower()
    try:
        if suffix == ".npy":
            arr = np.load(p, allow_pickle=False)
            if arr.dtype != bool:
                raise ValueError(f"--map {path}: .npy must hold a bool array (True = wall); got {arr.dtype}")
            occ = arr
        elif suffix == ".png":
            from PIL import Image

            with Image.open(p) as im:
                occ = np.asarray(im.convert("L")) < 128
        else:
            raise ValueError(f"--map {path}: unsupported file type {suffix!r}; allowed: .png, .npy")
    except ValueError as e:
        if str(e).startswith("--map"):
            raise
        raise ValueError(f"--map {path}: cannot read file ({e})") from None  # e.g. a truncated .npy
    except Exception as e:  # unreadable or corrupt file
        raise ValueError(f"--map {path}: cannot read file ({e})") from None
    if occ.ndim != 2 or min(occ.shape) < 16:
        raise ValueError(f"--map {path}: must be a 2-D grid of at least 16 x 16 cells; got shape {occ.shape}")
    if occ.all():
        raise ValueError(f"--map {path}: no free space (every cell is a wall)")
    occ = occ.copy()
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True  # close the border
    return np.where(occ, wall_height_m, 0.0).astype(np.float32)
