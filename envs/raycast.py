"""2.5D depth rendering: exact ray-grid traversal per image column plus analytic human cylinders.

World: a height grid heights[H, W] (metres; 0 = floor, row = y, column = x, cell (r, c)
centred at (c * res, r * res)), humans as vertical cylinders. Camera: pinhole, tilted down
by ``tilt_deg``, at ``height_m`` above the floor, looking along the robot's heading.

Rays are cast in groups that share one horizontal direction: with zero tilt, the pixels of
one image column (so W groups of H pixels: the fast default); with tilt, every pixel alone. Along it, the cells crossed and the
distance t_k at which each is entered are exact (all x and y grid-line crossings, sorted).
A pixel's ray has slope s (height gained per metre travelled horizontally); it hits cell k's
face iff h_cam + s t_k <= top_k, i.e. s <= (top_k - h_cam) / t_k, and the first such k is a
``searchsorted`` in the running maximum of that quantity. (A ray that passes over a box's
edge and comes down on its top inside the cell is taken at the next face: at most one cell
too far.) The floor is hit at t = h_cam / -s. The output is z-depth (along the optical
axis), as Habitat renders it; pixels with no return within ``max_depth_m`` are 0.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["render_depth", "camera_rays"]


def camera_rays(cam):
    """Ray groups sharing one horizontal direction.

    Camera frame: x right, y down, z forward; pixel (u, v) has ray q = ((u - c_x)/f,
    (v - c_y)/f, 1), whose z-depth is 1 per unit of q. Tilted down by tau, q in the robot
    frame (forward, left, up) is R q = (cos tau - y sin tau, -x, -sin tau - y cos tau), R the
    rotation pitching the optical axis down by tau (the paper's eq. 2). With its
    horizontal length l, a hit at horizontal distance t has z-depth t / l, and the ray gains
    height s = up / l per metre.

    Static NumPy constants (float64). Returns (alpha [R] azimuths left of the heading (rad), slope [R, P], inv_len [R, P],
    layout) where with zero tilt R = width (one group per column, P = height) and otherwise
    R = height * width (P = 1); ``layout(x[R, P])`` gives the [height, width] image.
    """
    f = cam.focal_px
    cx, cy = (cam.width - 1) / 2.0, (cam.height - 1) / 2.0
    xu = (np.arange(cam.width, dtype=np.float64) - cx) / f
    yv = (np.arange(cam.height, dtype=np.float64) - cy) / f
    tau = math.radians(cam.tilt_deg)
    x, y = np.meshgrid(xu, yv)  # [h, w]
    fwd = math.cos(tau) - y * math.sin(tau)
    up = -math.sin(tau) - y * math.cos(tau)
    length = np.sqrt(fwd ** 2 + x ** 2)
    alpha = np.arctan2(-x, fwd)
    slope = up / length
    if cam.tilt_deg == 0.0:  # all pixels of a column share its azimuth
        return alpha[0], slope.T, (1.0 / length).T, lambda a: a.T
    return alpha.ravel(), slope.reshape(-1, 1), (1.0 / length).reshape(-1, 1), \
        lambda a: a.reshape(cam.height, cam.width)


def axis_lines(p, d, res):
    """One axis of the rays [w] from p (m) with direction component d: (b, s, g, safe_d) for
    ``line_crossings``. The grid lines are at (c + 1/2) res, g = p / res + 1/2 in line units; the
    first line ahead is b, then every s (ceil - 1 backwards: an origin exactly on a line is
    leaving it, so its first line back is the one before)."""
    g = p / res + 0.5
    b = jnp.where(d > 0, jnp.floor(g) + 1.0, jnp.ceil(g) - 1.0)
    s = jnp.where(d > 0, 1.0, -1.0)
    safe_d = jnp.where(jnp.abs(d) < 1e-9, 1e-9, d)
    return b, s, g, safe_d


def line_crossings(b, s, g, safe_d, res, j):
    """Distances (m) along the rays [w] to their j-th grid line of one axis ahead (inf where
    not ahead); j float [..., K] broadcast against [w, 1]. Increasing in j."""
    t = ((b[:, None] + s[:, None] * j) - g) * res / safe_d[:, None]
    return jnp.where(t > 0, t, jnp.inf)


_RANK_WINDOW = 5


def crossing_rank(v, b, s, g, safe_d, res, n: int, right: bool):
    """How many of the n sorted crossings ``line_crossings(b, s, g, safe_d, res, 0..n-1)`` lie
    below v [w, K] (or at most v when ``right``), as ``searchsorted`` counts them: the crossings
    are linear in their index, so invert that for an estimate (off by far less than one) and
    count exactly over a window of crossings around it, computed as the list computes them."""
    est = ((v * safe_d[:, None] / res + g) - b[:, None]) / s[:, None]
    lo = jnp.clip(jnp.floor(est) - 2.0, 0.0, float(n))  # every crossing below lo is below v
    count = lo.astype(jnp.int32)
    for m in range(_RANK_WINDOW):
        j = lo + m
        a = line_crossings(b, s, g, safe_d, res, j)
        count = count + ((j < n) & ((a <= v) if right else (a < v))).astype(jnp.int32)
    return count


def column_cells(heights, res, origin_xy, heading_dirs, n_cross: int):
    """Entry distances t[w, K] (m) and top heights top[w, K] of the cells each column ray crosses.

    The grid lines are at (c + 1/2) res in x and (r + 1/2) res in y; beyond the map every
    cell counts as a wall of height 1e3 (nothing is seen through the map edge).
    """
    H, W = heights.shape
    x0, y0 = origin_xy
    dx, dy = heading_dirs[:, 0], heading_dirs[:, 1]  # [w]
    k = jnp.arange(n_cross, dtype=jnp.float32)
    bx, sx, gx, safe_dx = axis_lines(x0, dx, res)
    by, sy, gy, safe_dy = axis_lines(y0, dy, res)
    tx = line_crossings(bx, sx, gx, safe_dx, res, k[None, :])  # [w, K], sorted
    ty = line_crossings(by, sy, gy, safe_dy, res, k[None, :])
    # Merge the two sorted lists instead of sorting (a sort of [w, 2K] was most of the cost):
    # each entry's place is its own index plus its rank in the other list (ties: x first).
    pos_x = k.astype(jnp.int32)[None] + crossing_rank(tx, by, sy, gy, safe_dy, res, n_cross, False)
    pos_y = k.astype(jnp.int32)[None] + crossing_rank(ty, bx, sx, gx, safe_dx, res, n_cross, True)
    rows = jnp.arange(tx.shape[0])[:, None]
    t = jnp.zeros((tx.shape[0], 2 * n_cross), tx.dtype).at[rows, pos_x].set(tx).at[rows, pos_y].set(ty)
    t = t[:, :n_cross]  # [w, K]
    # the cell entered at t_k: probe just past the crossing
    probe = t + 1e-4 * res
    px = x0 + probe * dx[:, None]
    py = y0 + probe * dy[:, None]
    c = jnp.round(px / res).astype(jnp.int32)
    r = jnp.round(py / res).astype(jnp.int32)
    inside = (c >= 0) & (c < W) & (r >= 0) & (r < H)
    top = jnp.where(inside, heights[jnp.clip(r, 0, H - 1), jnp.clip(c, 0, W - 1)], 1e3)
    top = jnp.where(jnp.isfinite(t), top, 0.0)
    return t, top


def _human_hits(origin_xy, dirs, centres, valid, radius):
    """Entry distance t[w, N] (m) of each column ray into each human's circle (inf if none)."""
    rel = centres - jnp.stack(origin_xy)[None, :]  # [N, 2]
    b = dirs @ rel.T  # [w, N]: projection of each centre on each ray
    c2 = jnp.sum(rel * rel, axis=-1)[None, :] - radius ** 2
    disc = b * b - c2
    t = b - jnp.sqrt(jnp.maximum(disc, 0.0))
    hit = (disc >= 0) & (t > 0) & valid[None, :]
    return jnp.where(hit, t, jnp.inf)


def render_depth(cam, heights, res, pose, human_xy, human_valid, human_radius, human_height,
                 key=None):
    """Z-depth image float32[cam.height, cam.width] in metres (0 = no return).

    heights: float32[H, W] metres; res: metres per cell; pose: [3] (x, y, heading);
    human_xy: [N, 2]; human_valid: bool[N]. With ``cam.noise_std_m`` > 0 and a key,
    Gaussian noise is added to valid pixels.
    """
    alpha, slope, inv_len, layout = camera_rays(cam)  # [R], [R, P], [R, P]
    theta = pose[2] + alpha
    dirs = jnp.stack([jnp.cos(theta), jnp.sin(theta)], axis=-1)  # [R, 2]
    reach = cam.max_depth_m / float(np.min(inv_len))
    alpha, slope, inv_len = (jnp.asarray(x, jnp.float32) for x in (alpha, slope, inv_len))  # longest horizontal run within range
    n_cross = int(math.ceil(math.sqrt(2.0) * reach / res)) + 2
    t, top = column_cells(heights, res, (pose[0], pose[1]), dirs, n_cross)  # [R, K]
    h = cam.height_m
    val = jnp.where(jnp.isfinite(t), (top - h) / jnp.maximum(t, 1e-6), -jnp.inf)
    run = jax.lax.associative_scan(jnp.maximum, val, axis=1)  # cummax; XLA:CPU's reduce-window form is O(K^2)
    # first crossing k whose face the ray passes below: run[k] >= slope
    idx = jax.vmap(lambda r, s: jnp.searchsorted(r, s, side="left"))(run, slope)  # [R, P]
    t_pad = jnp.concatenate([t, jnp.full((t.shape[0], 1), jnp.inf)], axis=1)
    t_wall = jnp.take_along_axis(t_pad, idx, axis=1)
    t_floor = jnp.where(slope < 0, h / jnp.maximum(-slope, 1e-9), jnp.inf)
    th = _human_hits((pose[0], pose[1]), dirs, human_xy, human_valid, human_radius)  # [R, N]
    hum_top = (human_height - h) / jnp.maximum(th, 1e-6)
    hum_ok = slope[:, :, None] <= hum_top[:, None, :]  # [R, P, N]
    t_h = jnp.min(jnp.where(hum_ok, th[:, None, :], jnp.inf), axis=-1)
    t_hit = jnp.minimum(jnp.minimum(t_wall, t_floor), t_h)
    z = layout(t_hit * inv_len)
    ok = (z <= cam.max_depth_m) & (z >= cam.min_depth_m) & jnp.isfinite(z)
    if cam.noise_std_m > 0 and key is not None:
        z = z + cam.noise_std_m * jax.random.normal(key, z.shape)
    return jnp.where(ok, z, 0.0).astype(jnp.float32)
