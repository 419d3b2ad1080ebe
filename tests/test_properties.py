"""Property-based checks (hypothesis): random maps, poses, goals and humans; invariants that hold
for every input. Shapes are fixed, so each jitted function compiles once."""

import math

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from skimage.measure import label

from sncore import planner, prediction
from sncore.eikonal import UNREACHABLE, distance_field

H = W = 24
SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)

_traversable = jax.jit(planner.traversable, static_argnums=(5,))
_field = jax.jit(distance_field)
_action = jax.jit(planner.choose_action)
_hist = jax.jit(prediction.history_prediction, static_argnums=(2,))


@st.composite
def grids(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    density = draw(st.floats(0.0, 0.45))
    rng = np.random.default_rng(seed)
    occ = rng.random((H, W)) < density
    agent = rng.uniform(0, W - 1, size=2)
    goal = rng.uniform(0, W - 1, size=2)
    return occ, agent, goal


@SETTINGS
@given(grids(), st.integers(0, 3), st.integers(0, 3))
def test_the_robots_own_cells_are_always_traversable(g, dil, gdil):
    occ, agent, goal = g
    free, source = _traversable(jnp.asarray(occ), jnp.asarray(agent, jnp.float32), jnp.asarray(goal, jnp.float32),
                                jnp.float32(dil), jnp.float32(gdil), 3)
    free, source = np.asarray(free), np.asarray(source)
    r, c = int(round(agent[1])), int(round(agent[0]))
    assert free[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].all()
    # sources are traversable, and exist whenever anything is traversable (goal snapping)
    assert not (source & ~free).any()
    assert source.any()


@SETTINGS
@given(grids())
def test_field_is_zero_on_sources_one_lipschitz_and_finite_exactly_where_connected(g):
    occ, agent, goal = g
    free = ~occ
    src = np.zeros((H, W), bool)
    src[int(round(goal[1])), int(round(goal[0]))] = True
    f = np.asarray(_field(jnp.asarray(free), jnp.asarray(src)))
    finite = f < 0.5 * UNREACHABLE
    # zero on the (free) source, non-negative everywhere
    assert np.all(f[src & free] == 0.0) and np.all(f >= 0)
    # finite exactly on the free cells 4-connected to the source (an independent labelling)
    lab = label(free, connectivity=1)
    want = np.isin(lab, np.unique(lab[src & free])) & free & (lab > 0)
    np.testing.assert_array_equal(finite, want)
    # grows by at most 1 per 4-neighbour step; across a diagonal whose two corner cells are free,
    # by at most 1 + 1/sqrt(2): the first-order scheme's value there (the exact distance's sqrt(2)
    # is not a bound for it: from a source cell, the diagonal neighbour reads 1.707)
    for dr, dc, lim in [(0, 1, 1.0), (1, 0, 1.0), (1, 1, 1 + 1 / math.sqrt(2)), (1, -1, 1 + 1 / math.sqrt(2))]:
        a, b = _pairs(f, dr, dc)
        both = (a < 0.5 * UNREACHABLE) & (b < 0.5 * UNREACHABLE)
        if dr and dc:  # corners (r + 1, c) and (r, c + dc) of the pair (r, c) -> (r + 1, c + dc)
            if dc > 0:
                both &= free[1:, : W - 1] & free[: H - 1, 1:]
            else:
                both &= free[1:, 1:] & free[: H - 1, : W - 1]
        assert np.all(np.abs(a - b)[both] <= lim + 1e-4), (dr, dc, np.abs(a - b)[both].max())


def _pairs(arr, dr, dc):
    """(arr[r, c], arr[r + dr, c + dc]) over every cell pair inside the grid; dr in {0, 1}."""
    h, w = arr.shape
    if dc >= 0:
        return arr[: h - dr, : w - dc], arr[dr:, dc:]
    return arr[: h - dr, -dc:], arr[dr:, : w + dc]


@SETTINGS
@given(st.floats(-math.pi, math.pi), st.floats(-math.pi, math.pi), st.floats(0.5, 10.0))
def test_the_action_turns_toward_the_short_term_goal(heading, bearing, dist):
    agent = np.array([10.0, 10.0])
    target = agent + dist * np.array([math.cos(bearing), math.sin(bearing)])
    a = int(_action(jnp.asarray(agent, jnp.float32), jnp.float32(heading), jnp.asarray(target, jnp.float32),
                    jnp.bool_(False), jnp.bool_(True)))
    err = (bearing - heading + math.pi) % (2 * math.pi) - math.pi
    if abs(abs(err) - math.radians(15)) < 1e-3 or abs(abs(err) - math.pi) < 1e-3:
        return  # on the threshold (or straight behind): float32 decides
    if abs(err) <= math.radians(15):
        assert a == planner.FORWARD
    else:
        assert a == (planner.LEFT if err > 0 else planner.RIGHT)
        # one turn step brings the goal closer to straight ahead
        turned = heading + (math.radians(15) if a == planner.LEFT else -math.radians(15))
        err2 = (bearing - turned + math.pi) % (2 * math.pi) - math.pi
        assert abs(err2) < abs(err)


@SETTINGS
@given(st.integers(0, 2**31 - 1), st.integers(2, 10))
def test_history_prediction_reproduces_any_straight_walk(seed, n_valid):
    """A human on a straight line at constant speed is predicted exactly on that line."""
    rng = np.random.default_rng(seed)
    p0, v = rng.normal(size=2) * 5, rng.normal(size=2) * 0.2
    n = 10
    t = np.arange(n)
    xy = p0[None] + t[:, None] * v[None]
    valid = t >= n - n_valid
    pred, ok = _hist(jnp.asarray(xy[None], jnp.float32), jnp.asarray(valid[None]), 5)
    want = p0[None] + (n - 1 + np.arange(1, 6))[:, None] * v[None]
    assert bool(ok[0])
    np.testing.assert_allclose(np.asarray(pred[0]), want, atol=2e-3)
