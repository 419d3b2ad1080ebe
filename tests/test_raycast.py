"""The depth ray caster against closed-form geometry and a plain NumPy per-pixel marcher."""

import math

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from envs.config import CameraConfig
from envs import raycast
from envs.raycast import render_depth

RES = 0.05


def _robot_ray(x, y, tau):
    """Pixel ray q = (x, y, 1) (camera: right, down, forward) in the robot frame (forward, left,
    up): the axes swapped, then a rotation pitching the optical axis down by tau (a matrix)."""
    axes = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    c, s = math.cos(tau), math.sin(tau)
    pitch = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # (1, 0, 0) -> (cos, 0, -sin)
    return pitch @ axes @ np.array([x, y, 1.0])


def np_caster(cam, heights, res, pose, hxy, hvalid, hr, hh, step=0.002):
    """Independent reference: march every pixel's 3-D ray in small steps."""
    f = cam.focal_px
    cx, cy = (cam.width - 1) / 2, (cam.height - 1) / 2
    tau = math.radians(cam.tilt_deg)
    out = np.zeros((cam.height, cam.width))
    H, W = heights.shape
    for v in range(cam.height):
        for u in range(cam.width):
            x, y = (u - cx) / f, (v - cy) / f
            fw, left, up = _robot_ray(x, y, tau)
            c, s = math.cos(pose[2]), math.sin(pose[2])
            dx, dy = fw * c - left * s, fw * s + left * c  # world direction per unit z-depth
            lam = 0.0
            while lam < cam.max_depth_m + 0.01:
                lam += step
                px, py, pz = pose[0] + lam * dx, pose[1] + lam * dy, cam.height_m + lam * up
                if pz <= 0:
                    break
                ci, ri = int(round(px / res)), int(round(py / res))
                top = heights[ri, ci] if (0 <= ri < H and 0 <= ci < W) else 1e3
                if pz <= top:
                    break
                if any(hvalid[k] and pz <= hh and math.hypot(px - hxy[k][0], py - hxy[k][1]) <= hr
                       for k in range(len(hvalid))):
                    break
            else:
                lam = 0.0
            out[v, u] = lam if lam <= cam.max_depth_m else 0.0
    return out


# jitted as the simulator calls it: run op by op, each call compiled a hundred small programs
_render_depth = jax.jit(render_depth, static_argnums=(0, 2, 6, 7))


def render(cam, heights, pose, hxy=None, hvalid=None):
    hxy = np.zeros((1, 2), np.float32) if hxy is None else hxy
    hvalid = np.zeros(1, bool) if hvalid is None else hvalid
    return np.asarray(_render_depth(cam, jnp.asarray(heights), RES, jnp.asarray(pose, jnp.float32),
                                   jnp.asarray(hxy, jnp.float32), jnp.asarray(hvalid), 0.3, 1.7))


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, math.pi, -math.pi / 2])
def test_wall_ahead_gives_its_distance(heading):
    cam = CameraConfig(width=32, height=24)
    n = 160
    hm = np.zeros((n, n), np.float32)
    c = np.array([80, 80])
    d_cells = 30  # wall face 29.5 cells ahead of the robot's cell centre
    dirv = np.round([math.cos(heading), math.sin(heading)]).astype(int)
    ys, xs = np.mgrid[:n, :n]
    along = (xs - c[0]) * dirv[0] + (ys - c[1]) * dirv[1]
    hm[along >= d_cells] = 2.5
    d = render(cam, hm, [c[0] * RES, c[1] * RES, heading])
    want = (d_cells - 0.5) * RES
    mid = cam.width // 2
    # rows that see the wall (above the floor's horizon crossing) at the centre columns
    f = cam.focal_px
    for v in range(cam.height):
        yc = (v - (cam.height - 1) / 2) / f
        floor_z = cam.height_m / yc if yc > 0 else np.inf
        if floor_z > want + 0.05:
            assert d[v, mid] == pytest.approx(want, abs=1e-4)
    # every column sees a plane at z-depth `want` (z-depth, not ray length)
    v0 = 2
    assert np.allclose(d[v0], want, atol=1e-4)


@pytest.mark.parametrize("tilt", [15.0, -20.0, 50.0])
def test_tilted_camera_sees_a_wall_at_its_z_depth_closed_form(tilt):
    """A tilted pinhole camera is the level one rotated: a wall 1.5 m ahead reads, in every pixel
    that meets it before the floor, z-depth 1.475 / forward(R q) (R the pitch as a matrix), and the
    floor h / -up(R q); a sheared camera (a row below the axis looking farther) fails this."""
    cam = CameraConfig(width=16, height=12, tilt_deg=tilt)
    hm = np.zeros((200, 200), np.float32)
    hm[:, 130:] = 40.0  # a wall, tall enough that no upward pixel passes over it
    pose = [5.0, 5.0, 0.0]  # cell 100: the wall's face is 29.5 cells = 1.475 m ahead
    d = render(cam, hm, pose)
    f = cam.focal_px
    cx, cy = (cam.width - 1) / 2, (cam.height - 1) / 2
    tau = math.radians(tilt)
    walls = 0
    for v in range(cam.height):
        for u in range(cam.width):
            fw, left, up = _robot_ray((u - cx) / f, (v - cy) / f, tau)
            wall = 1.475 / fw
            floor = cam.height_m / -up if up < 0 else np.inf
            want = min(wall, floor)
            walls += wall < floor
            assert d[v, u] == pytest.approx(want if want <= cam.max_depth_m else 0.0, abs=2e-3), (v, u)
    assert walls >= 16  # the wall is seen (at 50 degrees down only the top rows see it)


@pytest.mark.parametrize("tilt", [0.0, 15.0])
def test_floor_pixels_closed_form(tilt):
    cam = CameraConfig(width=32, height=24, tilt_deg=tilt)
    hm = np.zeros((320, 320), np.float32)  # edges (walls) over 6.5 m from the camera: out of range
    d = render(cam, hm, [8.0, 8.0, 0.3])
    f = cam.focal_px
    cy = (cam.height - 1) / 2
    tau = math.radians(tilt)
    for v in range(cam.height):
        yc = (v - cy) / f
        denom = math.sin(tau) + yc * math.cos(tau)
        want = cam.height_m / denom if denom > 0 else 0.0  # h f / (v - c_y) at zero tilt
        if want > cam.max_depth_m:
            want = 0.0
        np.testing.assert_allclose(d[v], want, atol=1e-4, rtol=1e-5)


def test_matches_numpy_marcher_on_random_scenes():
    rng = np.random.default_rng(0)
    errs = []
    for trial in range(3):
        cam = CameraConfig(width=12, height=9, tilt_deg=[0.0, 0.0, 10.0][trial])
        n = 100
        hm = np.zeros((n, n), np.float32)
        hm[:2] = hm[-2:] = hm[:, :2] = hm[:, -2:] = 2.5
        for _ in range(6):
            y, x = rng.integers(5, n - 15, 2)
            hy, hx = rng.integers(2, 12, 2)
            hm[y:y + hy, x:x + hx] = rng.choice([0.5, 0.8, 2.5])
        hm[45:56, 45:56] = 0
        pose = np.array([2.5, 2.5, rng.uniform(-np.pi, np.pi)], np.float32)
        hxy = np.array([[2.5 + 1.5 * math.cos(pose[2]), 2.5 + 1.5 * math.sin(pose[2])], [0.5, 0.5]], np.float32)
        hvalid = np.array([True, False])
        got = render(cam, hm, pose, hxy, hvalid)
        ref = np_caster(cam, hm, RES, pose, hxy, hvalid, 0.3, 1.7)
        errs.append(np.abs(got - ref).ravel())
    errs = np.concatenate(errs)
    # the reference's step is 2 mm; box tops are taken at the next face (<= one cell)
    assert np.median(errs) < 0.005
    assert np.mean(errs < 0.06) >= 0.95


def test_human_occludes():
    cam = CameraConfig(width=16, height=12)
    hm = np.zeros((200, 200), np.float32)
    hm[:, 150:] = 2.5
    pose = [5.0, 5.0, 0.0]
    d_no = render(cam, hm, pose)
    d_h = render(cam, hm, pose, np.array([[6.0, 5.0]], np.float32), np.array([True]))
    mid = cam.width // 2
    assert d_no[3, mid] == pytest.approx(2.475, abs=1e-3)
    assert d_h[3, mid] == pytest.approx(0.7, abs=0.02)  # the cylinder's front at 1.0 - 0.3 m
    d_inv = render(cam, hm, pose, np.array([[6.0, 5.0]], np.float32), np.array([False]))
    np.testing.assert_array_equal(d_inv, d_no)


_column_cells = jax.jit(raycast.column_cells, static_argnums=(1, 4))


def _crossings(origin, heading, n=120):
    """The caster's first n grid-line crossings [w, n] of each column ray (m, merged), and the
    x and y lists it merges."""
    cam = CameraConfig(width=16, height=4)
    alpha = raycast.camera_rays(cam)[0]
    th = jnp.float32(heading) + jnp.asarray(alpha, jnp.float32)
    dirs = jnp.stack([jnp.cos(th), jnp.sin(th)], -1)
    x0, y0 = (jnp.float32(v) for v in origin)
    t, _ = _column_cells(jnp.zeros((40, 40)), RES, (x0, y0), dirs, n)
    return np.asarray(t), np.asarray(dirs, np.float64), (float(x0), float(y0))


def _true_crossings(origin, dirs, n):
    """Float64: distances > 0 at which each ray meets the lines x, y = (c + 1/2) res, sorted."""
    out = []
    for d in dirs:
        ts = []
        for p, dd in zip(origin, d):
            if abs(dd) < 1e-9:
                continue
            c = np.arange(-200, 200)
            t = ((c + 0.5) * RES - p) / dd
            ts.append(t[t > 1e-6])  # a line within float32 rounding of the origin is the one it is on
        out.append(np.sort(np.concatenate(ts))[:n])
    return np.stack(out)


@pytest.mark.parametrize("origin, heading", [
    ((0.613, 1.237), 0.7), ((1.9, 0.2), -2.9), ((0.55, 1.0), 0.0), ((0.55, 1.0), math.pi / 2),
    ((0.55, 1.0), math.pi), ((0.55, 1.0), -math.pi / 2),
    # origins exactly on a grid line, heading back across it and away from it
    ((0.475, 0.33), math.pi - 0.2), ((0.475, 0.33), 0.2), ((0.71, 0.625), -math.pi / 2 + 0.3),
    ((0.725, 0.625), math.pi / 2 + 0.3)])
def test_the_crossings_are_every_grid_line_ahead_in_order(origin, heading):
    """The merged crossings (closed-form ranks of two sorted lists) are the distances to every
    grid line ahead of the ray, in order, without repeats or gaps: float64 geometry, including
    rays along the axes and origins on a grid line."""
    t, dirs, o = _crossings(origin, heading)
    want = _true_crossings(o, dirs, t.shape[1])
    assert (np.diff(t, axis=1) >= 0).all()
    np.testing.assert_allclose(t, want, rtol=1e-5, atol=1e-6)


def test_the_merge_is_the_sort_of_both_lists_bit_for_bit():
    """For random origins and headings the merge equals NumPy's sort of the union of the two
    lists as the caster computes them, to the bit (the ranks count exactly, ties included)."""
    rng = np.random.default_rng(5)
    k = jnp.arange(120, dtype=jnp.float32)[None]
    one_list = jax.jit(lambda p, d: raycast.line_crossings(*raycast.axis_lines(p, d, RES), RES, k))
    for _ in range(40):
        origin = (rng.uniform(0, 2), rng.uniform(0, 2))
        t, dirs, _ = _crossings(origin, rng.uniform(-math.pi, math.pi))
        lists = []
        for p, d in zip(origin, jnp.asarray(dirs, jnp.float32).T):
            lists.append(np.asarray(one_list(jnp.float32(p), d)))
        np.testing.assert_array_equal(t, np.sort(np.concatenate(lists, 1), 1)[:, :120])


def test_the_rank_counts_ties_as_searchsorted_does():
    """Ranks of values equal to list entries (ties) and of values between and beyond them: the
    count below (left) or at most (right), as np.searchsorted gives them."""
    rng = np.random.default_rng(6)
    d = jnp.asarray(np.stack([np.cos(a) for a in rng.uniform(-math.pi, math.pi, 8)]), jnp.float32)
    b, s, g, safe = raycast.axis_lines(jnp.float32(rng.uniform(0, 2)), d, RES)
    n = 50
    lst = raycast.line_crossings(b, s, g, safe, RES, jnp.arange(n, dtype=jnp.float32)[None])
    mid = 0.5 * (lst[:, 1:] + lst[:, :-1])
    v = jnp.concatenate([lst, mid, lst[:, -1:] * 2, jnp.zeros((8, 1)), jnp.full((8, 1), jnp.inf)], 1)
    for right in (False, True):
        got = np.asarray(jax.jit(raycast.crossing_rank, static_argnums=(5, 6, 7))(v, b, s, g, safe, RES, n, right))
        want = np.stack([np.searchsorted(np.asarray(lst[i]), np.asarray(v[i]), side="right" if right else "left")
                         for i in range(8)])
        np.testing.assert_array_equal(got, want)
