"""sncore.projection against independent computations: the pinhole camera as rotation matrices
(eqs. 1-3), a NumPy scatter of the points into the map's height band (eq. 5), and the whole-map
merge that the patch update must equal. Small cameras and maps: each case compiles in a moment."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from envs.config import CameraConfig
from sncore import coords, projection
from sncore.config import PolicyConfig


def _cfg(tilt=0.0, max_depth=5.0, **kw):
    kw.setdefault("map_cells", 160)
    kw.setdefault("window_cells", 64)
    return PolicyConfig.for_camera(CameraConfig(width=12, height=9, tilt_deg=tilt, max_depth_m=max_depth), **kw)


def _np_points(depth, pose, cfg):
    """World points [h*w, 3] of a z-depth image: q = D (x, y, 1) in the camera (right, down,
    forward), axes to the robot's (forward, left, up), pitched down by the tilt, lifted by the
    camera height, turned by the heading and moved to the pose (float64 matrices)."""
    f = cfg.focal_px
    v, u = np.mgrid[:cfg.cam_height, :cfg.cam_width]
    q = np.stack([(u - (cfg.cam_width - 1) / 2) / f, (v - (cfg.cam_height - 1) / 2) / f, np.ones(u.shape)], -1)
    q = q * np.asarray(depth, np.float64)[..., None]
    axes = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    t = math.radians(cfg.cam_tilt_deg)
    pitch = np.array([[math.cos(t), 0.0, math.sin(t)], [0.0, 1.0, 0.0], [-math.sin(t), 0.0, math.cos(t)]])
    c, s = math.cos(pose[2]), math.sin(pose[2])
    yaw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p = q @ (yaw @ pitch @ axes).T + np.array([pose[0], pose[1], cfg.cam_height_m])
    return p.reshape(-1, 3)


@pytest.mark.parametrize("tilt", [0.0, 15.0, -20.0, 50.0])
def test_depth_to_points_is_the_rotated_pinhole(tilt):
    cfg = _cfg(tilt)
    rng = np.random.default_rng(int(tilt) + 100)
    for _ in range(5):
        depth = rng.uniform(0.2, 6.0, (cfg.cam_height, cfg.cam_width))
        pose = np.array([*rng.uniform(-4, 4, 2), rng.uniform(-math.pi, math.pi)])
        pts, valid = projection.depth_to_points(jnp.asarray(depth, jnp.float32), jnp.asarray(pose, jnp.float32), cfg)
        np.testing.assert_allclose(np.asarray(pts), _np_points(depth, pose, cfg), atol=2e-5 * 10)
        # z-depth: each point's offset from the camera, along the optical axis, is its depth
        t = math.radians(tilt)
        axis = np.array([math.cos(t) * math.cos(pose[2]), math.cos(t) * math.sin(pose[2]), -math.sin(t)])
        cam = np.array([pose[0], pose[1], cfg.cam_height_m])
        np.testing.assert_allclose((np.asarray(pts, np.float64) - cam) @ axis, depth.ravel(), atol=1e-4)
        np.testing.assert_array_equal(np.asarray(valid), ((depth >= cfg.depth_min_m) & (depth <= cfg.depth_max_m)).ravel())


def test_valid_depth_range_is_closed_at_both_ends():
    cfg = _cfg()
    depth = np.full((cfg.cam_height, cfg.cam_width), 3.0, np.float32)
    depth[0, :4] = [cfg.depth_min_m, np.nextafter(np.float32(cfg.depth_min_m), 0), cfg.depth_max_m,
                    np.nextafter(np.float32(cfg.depth_max_m), 10)]
    _, valid = projection.depth_to_points(jnp.asarray(depth), jnp.zeros(3), cfg)
    assert np.asarray(valid)[:4].tolist() == [True, False, True, False]
    assert np.asarray(valid)[4:].all()


def _np_project(pts, valid, start, cfg, origin, size):
    """NumPy scatter: a point marks its rounded map cell (shifted by the patch origin) as an obstacle
    when its height is in [z_min, cam height + z_max_extra], as floor when below z_min."""
    cells = np.round(np.asarray(coords.world_to_map(jnp.asarray(pts[:, :2], jnp.float32), start, cfg))).astype(int)
    obst, floor = np.zeros((size, size), bool), np.zeros((size, size), bool)
    for (c, r), z, ok in zip(cells, pts[:, 2], valid):
        r, c = r - origin[0], c - origin[1]
        if not ok or not (0 <= r < size and 0 <= c < size):
            continue
        if cfg.z_min_m <= z <= cfg.cam_height_m + cfg.z_max_extra_m:
            obst[r, c] = True
        elif z < cfg.z_min_m:
            floor[r, c] = True
    return obst, floor


@pytest.mark.parametrize("tilt", [0.0, 30.0])
def test_project_depth_equals_a_numpy_scatter_into_the_height_band(tilt):
    cfg = _cfg(tilt, map_cells=96)
    rng = np.random.default_rng(5 + int(tilt))
    counts = np.zeros(2, int)
    for i in range(6):
        depth = rng.uniform(0.3, 5.5, (cfg.cam_height, cfg.cam_width)).astype(np.float32)
        pose = jnp.asarray([*rng.uniform(-1, 1, 2), rng.uniform(-3, 3)], jnp.float32)
        start = jnp.asarray([*rng.uniform(-1, 1, 2), rng.uniform(-3, 3)], jnp.float32)
        pts, valid = (np.asarray(a) for a in projection.depth_to_points(jnp.asarray(depth), pose, cfg))
        # the whole map, and a patch whose edges cut through the points
        for origin, size in [((0, 0), None), ((int(rng.integers(20, 40)), int(rng.integers(20, 40))), 40)]:
            obst, floor = projection.project_depth(jnp.asarray(depth), pose, start, cfg, origin, size)
            want = _np_project(pts, valid, start, cfg, origin, cfg.map_cells if size is None else size)
            np.testing.assert_array_equal(np.asarray(obst), want[0])
            np.testing.assert_array_equal(np.asarray(floor), want[1])
            counts += [want[0].sum(), want[1].sum()]
    assert counts.min() >= 20  # both kinds of hit occur


def test_height_band_edges():
    """A flat camera (zero tilt) sees each pixel row's points at one height: put the band's edges
    on rows by choosing each row's depth, then read which cells are obstacles."""
    cfg = _cfg(map_cells=320)
    f = cfg.focal_px
    ys = (np.arange(cfg.cam_height) - (cfg.cam_height - 1) / 2) / f  # up = h - D y per row
    lower = [r for r in range(cfg.cam_height) if ys[r] > 0.05]
    upper = [r for r in range(cfg.cam_height) if ys[r] < -0.05]
    depth = np.full((cfg.cam_height, cfg.cam_width), 0.0, np.float32)
    for r in lower:  # heights just above z_min, then just below
        depth[r] = (cfg.cam_height_m - cfg.z_min_m - (1e-3 if r % 2 else -1e-3)) / ys[r]
    for r in upper:  # heights just below cam height + z_max_extra, then just above
        depth[r] = (cfg.z_max_extra_m + (-1e-3 if r % 2 else 1e-3)) / -ys[r]
    pts, valid = (np.asarray(a) for a in projection.depth_to_points(jnp.asarray(depth), jnp.zeros(3), cfg))
    z = pts[:, 2].reshape(cfg.cam_height, cfg.cam_width)[:, 0]
    for r in lower + upper:
        assert (r % 2 == 1) == (cfg.z_min_m <= z[r] <= cfg.cam_height_m + cfg.z_max_extra_m), (r, z[r])
    obst, floor = (np.asarray(a) for a in projection.project_depth(jnp.asarray(depth), jnp.zeros(3), jnp.zeros(3), cfg))
    want = _np_project(pts, valid, jnp.zeros(3), cfg, (0, 0), cfg.map_cells)
    np.testing.assert_array_equal(obst, want[0])
    np.testing.assert_array_equal(floor, want[1])
    assert obst.any() and floor.any()


def test_patch_update_equals_the_whole_map_merge():
    """update_static_map touches only the patch the camera reaches; the result equals merging the
    whole-map projection, with either clearing rule: near the start, and at each of the map's four
    edges facing it (the patch clipped there, points landing on the edge's cells)."""
    cfg = _cfg(max_depth=2.0, map_cells=200, window_cells=64)
    M, P = cfg.map_cells, projection.patch_cells(cfg)
    assert P < M - 40  # a patch, not the whole map
    rng = np.random.default_rng(11)
    start = jnp.asarray([0.3, -0.2, 0.4], jnp.float32)
    # (map col, row, map heading): three near the start, then each edge, facing it
    poses = [(100.3, 99.6, 0.5), (120.0, 70.2, 2.0), (75.4, 130.0, -2.5),
             (14.2, 100.0, math.pi), (185.6, 100.0, 0.0), (100.0, 14.3, -math.pi / 2), (100.0, 185.7, math.pi / 2)]
    for i, (col, row, h_map) in enumerate(poses):
        old = rng.random((M, M)) < 0.2
        depth = rng.uniform(0.3, 2.3, (cfg.cam_height, cfg.cam_width)).astype(np.float32)
        depth[rng.random(depth.shape) < 0.1] = 0.0  # no return
        xy = coords.map_to_world(jnp.asarray([col, row], jnp.float32), start, cfg)
        pose = jnp.asarray([xy[0], xy[1], h_map + start[2]], jnp.float32)
        obst, floor = (np.asarray(a) for a in projection.project_depth(jnp.asarray(depth), pose, start, cfg))
        if i >= 3:  # the patch is clipped at the edge it faces, and the edge's own cells are hit
            edge = [(obst | floor)[:, 0], (obst | floor)[:, -1], (obst | floor)[0], (obst | floor)[-1]][i - 3]
            assert edge.any(), i
        for released in (False, True):
            got = np.asarray(projection.update_static_map(jnp.asarray(old), jnp.asarray(depth), pose, start, cfg,
                                                          jnp.bool_(released)))
            np.testing.assert_array_equal(got, _np_merge(old, obst, floor, released), err_msg=str(i))


def _np_merge(old, obst, floor, released):
    """Obstacles added; cleared: floor-only cells (snmap), or (released) cells hit at all with no
    obstacle hit in their 3 x 3 neighbourhood."""
    if released:
        p = np.pad(obst, 1)
        near = np.zeros_like(obst)
        for dr in range(3):
            for dc in range(3):
                near |= p[dr:dr + obst.shape[0], dc:dc + obst.shape[1]]
        clear = (floor | obst) & ~near
    else:
        clear = floor & ~obst
    return (old | obst) & ~clear


def test_merge_frame_equals_the_numpy_rules():
    rng = np.random.default_rng(2)
    for _ in range(20):
        old, obst, floor = (rng.random((19, 19)) < p for p in (0.3, 0.1, 0.3))  # patches are square
        for released in (False, True):
            got = np.asarray(projection.merge_frame(jnp.asarray(old), jnp.asarray(obst), jnp.asarray(floor),
                                                    jnp.bool_(released)))
            np.testing.assert_array_equal(got, _np_merge(old, obst, floor, released))


def test_patch_holds_every_point_the_camera_can_return():
    """patch_cells: every pixel's point at depth_max, from any heading and any position of the robot
    inside its cell, rounds to a cell of the patch around the robot's cell (rows and columns
    A - P // 2 .. A - P // 2 + P - 1), for several cameras and resolutions, among them the
    released 160 x 120 camera tilted up until its top corners look level (the widest reach)."""
    def level_top(w, h, fov):  # the tilt at which the top row's rays are horizontal
        f = 0.5 * w / math.tan(math.radians(fov) / 2)
        return -math.degrees(math.atan((h - 1) / 2 / f))

    for w, h, fov, res, tilt in [(12, 9, 79.0, 0.05, 0.0), (80, 60, 79.0, 0.05, 0.0), (32, 8, 120.0, 0.1, 0.0),
                                 (16, 16, 40.0, 0.02, 0.0), (12, 30, 60.0, 0.05, 45.0),
                                 (160, 120, 79.0, 0.05, level_top(160, 120, 79.0)),
                                 (160, 120, 79.0, 0.05, -level_top(160, 120, 79.0))]:
        cfg = PolicyConfig.for_camera(CameraConfig(width=w, height=h, hfov_deg=fov, tilt_deg=tilt), map_cells=2048,
                                      window_cells=64, resolution_m=res)
        P = projection.patch_cells(cfg)
        depth = jnp.full((h, w), cfg.depth_max_m, jnp.float32)
        for heading in np.linspace(-math.pi, math.pi, 33):
            pts, _ = projection.depth_to_points(depth, jnp.asarray([0.0, 0.0, heading], jnp.float32), cfg)
            off = np.asarray(pts, np.float64)[:, :2] / res  # cells from the robot
            for sub in (-0.49, 0.0, 0.49):  # the robot anywhere in its cell
                cells = np.round(sub + off)  # the robot's cell is 0
                assert cells.min() >= -(P // 2) and cells.max() <= P - 1 - P // 2, (w, h, tilt, heading, sub)
