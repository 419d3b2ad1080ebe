"""sncore.coords against independent computations: complex-number rotations for the map frame,
brute-force searches for the window and the intermediate goal (random cases, odd and even maps)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from sncore import coords
from sncore.config import PolicyConfig

# an odd map (its centre is map_cells // 2, not map_cells / 2) and a for_env-like even one
CFGS = [PolicyConfig(map_cells=65, resolution_m=0.05, window_cells=33, ring_outer_cells=5.0),
        PolicyConfig(map_cells=256, resolution_m=0.1, window_cells=64)]


def _np_world_to_map(xy, start, cfg):
    """Rotate by minus the start heading (complex multiplication), scale, shift to the centre."""
    z = ((xy[..., 0] - start[0]) + 1j * (xy[..., 1] - start[1])) * np.exp(-1j * start[2])
    return np.stack([z.real, z.imag], -1) / cfg.resolution_m + cfg.map_cells // 2


@pytest.mark.parametrize("cfg", CFGS, ids=["odd", "even"])
def test_world_to_map_and_back_equal_a_complex_rotation(cfg):
    rng = np.random.default_rng(cfg.map_cells)
    for _ in range(20):
        start = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-math.pi, math.pi)])
        xy = rng.uniform(-3, 3, (4, 5, 2))  # batched [..., 2]: every point off the start's axes
        want = _np_world_to_map(xy, start, cfg)
        got = np.asarray(coords.world_to_map(jnp.asarray(xy, jnp.float32), jnp.asarray(start, jnp.float32), cfg))
        assert got.shape == (4, 5, 2)
        np.testing.assert_allclose(got, want, atol=2e-3)  # cells; float32 at up to 1,000 cells
        back = np.asarray(coords.map_to_world(jnp.asarray(want, jnp.float32), jnp.asarray(start, jnp.float32), cfg))
        np.testing.assert_allclose(back, xy, atol=1e-4)
        # one point ([2] -> [2])
        one = np.asarray(coords.world_to_map(jnp.asarray(xy[0, 0], jnp.float32), jnp.asarray(start, jnp.float32), cfg))
        assert one.shape == (2,)
        np.testing.assert_allclose(one, want[0, 0], atol=2e-3)
        one_back = np.asarray(coords.map_to_world(jnp.asarray(want[0, 0], jnp.float32),
                                                  jnp.asarray(start, jnp.float32), cfg))
        np.testing.assert_allclose(one_back, xy[0, 0], atol=1e-4)


def test_the_start_is_the_centre_and_its_heading_the_map_x_axis():
    cfg = CFGS[0]  # odd: centre cell 32
    start = jnp.array([1.5, -2.0, 2.0])
    np.testing.assert_allclose(np.asarray(coords.world_to_map(start[:2], start, cfg)), [32.0, 32.0], atol=1e-5)
    # 1 m ahead -> +20 cells along map x; 1 m to the left -> +20 cells along map y
    ahead = start[:2] + jnp.array([math.cos(2.0), math.sin(2.0)])
    left = start[:2] + jnp.array([-math.sin(2.0), math.cos(2.0)])
    np.testing.assert_allclose(np.asarray(coords.world_to_map(ahead, start, cfg)), [52.0, 32.0], atol=1e-4)
    np.testing.assert_allclose(np.asarray(coords.world_to_map(left, start, cfg)), [32.0, 52.0], atol=1e-4)
    # a heading along the start's is 0 on the map; one toward the start's left is +pi/2
    assert float(coords.heading_to_map(jnp.float32(2.0), start)) == pytest.approx(0.0, abs=1e-7)
    assert float(coords.heading_to_map(jnp.float32(2.0 + math.pi / 2), start)) == pytest.approx(math.pi / 2, abs=1e-6)


def test_heading_to_map_is_the_bearing_between_mapped_points():
    cfg = CFGS[1]
    rng = np.random.default_rng(3)
    for _ in range(20):
        start = jnp.asarray([*rng.uniform(-5, 5, 2), rng.uniform(-3, 3)], jnp.float32)
        p = rng.uniform(-3, 3, 2)
        theta = rng.uniform(-3, 3)
        q = p + 2.0 * np.array([math.cos(theta), math.sin(theta)])
        a, b = (np.asarray(coords.world_to_map(jnp.asarray(v, jnp.float32), start, cfg)) for v in (p, q))
        want = math.atan2(b[1] - a[1], b[0] - a[0])
        got = float(coords.heading_to_map(jnp.float32(theta), start))
        assert math.remainder(got - want, 2 * math.pi) == pytest.approx(0.0, abs=1e-4)


@pytest.mark.parametrize("cfg", CFGS, ids=["odd", "even"])
def test_window_origin_centres_the_window_and_stays_inside_the_map(cfg):
    M, W = cfg.map_cells, cfg.window_cells
    rng = np.random.default_rng(W)
    cells = np.concatenate([rng.uniform(-20, M + 20, (200, 2)), rng.integers(0, M, (50, 2)) + 0.5])
    for cell in cells:
        r, c = (int(v) for v in coords.window_origin(jnp.asarray(cell, jnp.float32), cfg))
        # brute force: the origins that keep the window inside, the one nearest to centring it
        ok = np.arange(0, M - W + 1)
        for got, x in ((r, cell[1]), (c, cell[0])):
            centre = int(np.round(x)) - W // 2  # numpy rounds half to even, as jnp.round does
            assert got == ok[np.argmin(np.abs(ok - centre))]
    # an agent well inside sits at the window's middle cell (W // 2 from its origin)
    r, c = coords.window_origin(jnp.array([M / 2.0 + 0.2, M / 2.0 - 0.2]), cfg)
    assert (int(r), int(c)) == (round(M / 2 - 0.2) - W // 2, round(M / 2 + 0.2) - W // 2)


def _np_intermediate_goal(agent, goal, size, use):
    lo, hi = 3.0, size - 4.0
    if np.all((goal >= 0) & (goal <= size - 1)):
        return np.clip(goal, lo, hi)
    d = goal - agent
    if use:  # the paper's eq. 10: min(W, H) / 3 along the way to the goal
        return np.clip(agent + d / np.linalg.norm(d) * size / 3.0, lo, hi)
    # the farthest point of a + s d, s in [0, 1], inside [lo, hi]^2 (bisection: the set is an
    # interval holding 0 since a, the agent clipped into the box, is inside)
    a = np.clip(agent, lo, hi)
    s0, s1 = 0.0, 1.0
    if np.all((a + d >= lo) & (a + d <= hi)):
        return a + d
    for _ in range(60):
        m = 0.5 * (s0 + s1)
        s0, s1 = (m, s1) if np.all((a + m * d >= lo - 1e-12) & (a + m * d <= hi + 1e-12)) else (s0, m)
    return np.clip(a + s0 * d, lo, hi)


def test_intermediate_goal_equals_the_rules_on_random_cases():
    size = 64
    rng = np.random.default_rng(7)
    seen = {"inside": 0, "outside": 0}
    for i in range(300):
        agent = rng.uniform(-2, size + 2, 2) if i % 5 == 0 else rng.uniform(5, size - 6, 2)
        goal = rng.uniform(-100, size + 100, 2) if i % 3 else rng.uniform(-1, size, 2)
        inside = np.all((goal >= 0) & (goal <= size - 1))
        seen["inside" if inside else "outside"] += 1
        for use in (True, False):
            got = np.asarray(coords.intermediate_goal(jnp.asarray(agent, jnp.float32), jnp.asarray(goal, jnp.float32),
                                                      size, jnp.bool_(use)))
            np.testing.assert_allclose(got, _np_intermediate_goal(agent, goal, size, use), atol=2e-3,
                                       err_msg=f"{agent} {goal} {use}")
    assert min(seen.values()) > 50


def test_intermediate_goal_inside_is_judged_on_the_closed_window():
    a = jnp.array([30.0, 30.0])
    # on the window's last cell (size - 1) the goal counts as inside (then clipped to size - 4)
    for g, want in [((63.0, 40.0), (60.0, 40.0)), ((0.0, 40.0), (3.0, 40.0)), ((40.0, 63.0), (40.0, 60.0))]:
        np.testing.assert_allclose(np.asarray(coords.intermediate_goal(a, jnp.array(g), 64, True)), want)
    # just outside: the intermediate goal, 64 / 3 cells from the agent toward it
    out = np.asarray(coords.intermediate_goal(a, jnp.array([63.01, 30.0]), 64, True))
    np.testing.assert_allclose(out, [30.0 + 64 / 3, 30.0], atol=1e-4)
    out = np.asarray(coords.intermediate_goal(a, jnp.array([30.0, -0.01]), 64, True))
    np.testing.assert_allclose(out, [30.0, 30.0 - 64 / 3], atol=1e-4)
