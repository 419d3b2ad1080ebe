"""sncore.planner's stages against NumPy rules written from their docstrings, on random small
grids: the traversable map and the goal's sources, the sources of an unreachable goal, the
short-term goal on the ring, and the disk mask."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from skimage.measure import label

from sncore import planner
from sncore.eikonal import UNREACHABLE

H, W = 26, 30
_traversable = jax.jit(planner.traversable, static_argnums=(5,))
_stg = jax.jit(planner.short_term_goal, static_argnums=(2, 3))
_snap = jax.jit(planner.snap_to_reachable)


def _np_dilate(mask, r):
    out = mask.copy()
    for dy, dx in zip(*np.nonzero(np.ones((2 * 7 + 1,) * 2))):
        dy, dx = dy - 7, dx - 7
        if dy * dy + dx * dx <= r * r:
            out |= np.roll(np.pad(mask, 7), (dy, dx), (0, 1))[7:7 + mask.shape[0], 7:7 + mask.shape[1]]
    return out


def _np_traversable(obst, agent, goal, dil, gdil):
    yy, xx = np.mgrid[:H, :W]
    free = ~_np_dilate(obst, dil)
    ar, ac = round(agent[1]), round(agent[0])  # numpy rounds half to even, as jnp.round
    free |= (np.abs(yy - ar) <= 1) & (np.abs(xx - ac) <= 1)
    gr, gc = np.round(goal[1]), np.round(goal[0])
    d = np.hypot(xx - gc, yy - gr)
    # the goal's disk, moved out by the distance to the nearest free cell (0 when its cell is free)
    return free, free & (d <= d[free].min() + gdil)


def test_traversable_equals_the_numpy_rule_on_random_grids():
    rng = np.random.default_rng(0)
    snapped = 0
    for i in range(60):
        obst = rng.random((H, W)) < rng.uniform(0.0, 0.12)
        if i % 4 == 0:
            obst[8:20, 10:24] = True  # a block the goal may sit in
        agent = rng.uniform(0, [W - 1, H - 1])
        goal = rng.uniform(0, [W - 1, H - 1]) if i % 4 else np.array([17.0, 14.0]) + rng.uniform(-2, 2, 2)
        # whole-cell dilations (the default 2.0) put cells exactly on the disk's edge (inclusive)
        dil, gdil = float(rng.integers(0, 4)), float(rng.integers(1, 4) if i % 2 else rng.uniform(0.5, 3.0))
        free, src = (np.asarray(a) for a in _traversable(jnp.asarray(obst), jnp.asarray(agent, jnp.float32),
                                                          jnp.asarray(goal, jnp.float32), jnp.float32(dil),
                                                          jnp.float32(gdil), 4))
        wf, ws = _np_traversable(obst, agent, goal, dil, gdil)
        np.testing.assert_array_equal(free, wf)
        np.testing.assert_array_equal(src, ws)
        gr, gc = (int(v) for v in np.round(goal[::-1]))
        snapped += not wf[gr, gc]
    assert snapped >= 5  # goals inside the inflated obstacles


def test_snap_to_reachable_equals_the_nearest_cells_of_the_agents_component():
    rng = np.random.default_rng(1)
    for i in range(30):
        free = rng.random((H, W)) > 0.3
        free[:, 14] = False  # a wall: the far side cut off (where no gap is left)
        if i % 2:
            free[rng.integers(0, H), 14] = True  # a door
        agent = np.array([rng.integers(0, 14), rng.integers(0, H)], float)
        free[int(agent[1]), int(agent[0])] = True
        goal = rng.uniform(0, [W - 1, H - 1])
        gdil = float(rng.integers(1, 3) if i % 2 == 0 else rng.uniform(0.5, 2.5))
        got = np.asarray(_snap(jnp.asarray(free), jnp.asarray(agent, jnp.float32), jnp.asarray(goal, jnp.float32),
                               jnp.float32(gdil), jnp.bool_(True)))
        lab = label(free, connectivity=1)  # the solver's 4-neighbour connectivity
        reach = lab == lab[int(agent[1]), int(agent[0])]
        yy, xx = np.mgrid[:H, :W]
        d = np.hypot(xx - np.round(goal[0]), yy - np.round(goal[1]))
        np.testing.assert_array_equal(got, reach & (d <= d[reach].min() + gdil))
    # disabled: no solve, only the agent's own cell is reached
    got = np.asarray(_snap(jnp.asarray(free), jnp.asarray(agent, jnp.float32), jnp.asarray(goal, jnp.float32),
                           jnp.float32(gdil), jnp.bool_(False)))
    assert got.sum() == 1 and got[int(agent[1]), int(agent[0])]


def _np_stg(field, agent, inner, outer):
    ar, ac = int(np.round(agent[1])), int(np.round(agent[0]))
    here = field[min(max(ar, 0), H - 1), min(max(ac, 0), W - 1)]
    best, best_v = None, np.inf
    R = int(math.ceil(outer))
    for dy in range(-R, R + 1):  # row-major over the ring's offsets: ties go to the first, as argmin
        for dx in range(-R, R + 1):
            dist = math.hypot(dy, dx)
            if not inner <= dist <= outer:
                continue
            r, c = ar + dy, ac + dx
            if not (0 <= r < H and 0 <= c < W):
                continue
            v = field[r, c]
            if here - v > 1.5 * dist or v >= 0.5 * UNREACHABLE:
                continue
            if v < best_v:
                best, best_v = (c, r), v
    ok = here < 0.5 * UNREACHABLE and best is not None
    return best, ok


@pytest.mark.parametrize("inner,outer", [(4.0, 5.0), (2.0, 3.5), (1.0, 1.0)])
def test_short_term_goal_equals_a_brute_force_over_the_ring(inner, outer):
    rng = np.random.default_rng(int(outer * 10))
    oks = 0
    for i in range(80):
        field = rng.uniform(0, 40, (H, W)).astype(np.float32).round(1)  # ties occur
        field[rng.random((H, W)) < 0.2] = UNREACHABLE
        if i % 5 == 0:  # a leak: a ring cell far lower than its distance allows
            field[rng.integers(0, H), rng.integers(0, W)] = -100.0
        agent = rng.uniform(-1, [W, H])  # near and past the edges too
        if i % 4 == 1:  # whole-cell distances to a point straight above or below the agent: equal
            # values on both sides of its column, so the ring's order decides between mirror cells
            ac, ar = int(np.clip(np.round(agent[0]), 0, W - 1)), int(np.clip(np.round(agent[1]), 0, H - 1))
            yy, xx = np.mgrid[:H, :W]
            field = np.round(np.hypot(xx - ac, yy - (ar + rng.choice([-12, 12])))).astype(np.float32)
        if i % 7 == 0:
            field[int(np.clip(np.round(agent[1]), 0, H - 1)), int(np.clip(np.round(agent[0]), 0, W - 1))] = UNREACHABLE
        stg, ok = _stg(jnp.asarray(field), jnp.asarray(agent, jnp.float32), inner, outer)
        want, wok = _np_stg(field, agent, inner, outer)
        assert bool(ok) == wok, i
        oks += wok
        if want is not None:
            assert tuple(np.asarray(stg).astype(int)) == want, i
    assert 20 <= oks < 80


def test_disk_mask_is_the_closed_disk():
    for centre, r in [((5.0, 7.0), 3.0), ((5.4, 6.6), 2.5), ((0.0, 0.0), 4.0), ((9.0, 3.0), 0.0)]:
        got = np.asarray(planner.disk_mask((12, 10), jnp.asarray(centre), jnp.float32(r)))
        yy, xx = np.mgrid[:12, :10]
        want = (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 <= r * r
        np.testing.assert_array_equal(got, want)
        assert got.sum() == want.sum() > 0 or r == 0.0


def test_choose_action_equals_the_rule_from_anywhere():
    """Forward when the bearing to the target is within turn_deg of the heading, else a turn
    toward it (left = counter-clockwise); stop at the goal or without a path. Agents and targets
    anywhere (not on the diagonal, where a swapped coordinate would pass)."""
    act = jax.jit(planner.choose_action, static_argnums=(5,))
    rng = np.random.default_rng(4)
    seen = set()
    for i in range(200):
        agent, target = rng.uniform(0, 60, 2), rng.uniform(0, 60, 2)
        heading = rng.uniform(-2 * math.pi, 2 * math.pi)
        at_goal, has_path = bool(rng.random() < 0.1), bool(rng.random() > 0.1)
        turn = float(rng.choice([15.0, 4.77]))
        err = math.remainder(math.atan2(target[1] - agent[1], target[0] - agent[0]) - heading, 2 * math.pi)
        if abs(abs(err) - math.radians(turn)) < 1e-4 or abs(abs(err) - math.pi) < 1e-4:
            continue
        want = (planner.STOP if at_goal or not has_path else planner.FORWARD if abs(err) <= math.radians(turn)
                else planner.LEFT if err > 0 else planner.RIGHT)
        got = act(jnp.asarray(agent, jnp.float32), jnp.float32(heading), jnp.asarray(target, jnp.float32),
                  jnp.bool_(at_goal), jnp.bool_(has_path), turn)
        assert int(got) == want, i
        seen.add(want)
    assert seen == {planner.STOP, planner.FORWARD, planner.LEFT, planner.RIGHT}


def test_trace_path_is_the_steepest_descent():
    """The path drawn by render: n steps of the lowest 8-neighbour (the first in row-major order
    among equal ones, the cell itself included), from the agent's rounded cell."""
    rng = np.random.default_rng(6)
    yy, xx = np.mgrid[:H, :W]
    corners = [(H - 1, W - 1), (0, 0), (H - 1, 0), (0, W - 1)]  # paths that end on the grid's edges
    for i in range(14):
        g = np.array(corners[i - 10]) if i >= 10 else rng.integers(0, [H, W])
        field = np.hypot(xx - g[1], yy - g[0]).astype(np.float32)
        if i % 2:
            field = np.round(field + rng.uniform(0, 2, (H, W))).astype(np.float32)  # ties and plateaus
        agent = rng.uniform(0, [W - 1, H - 1]) if i < 10 else np.array([W - 1 - g[1], H - 1 - g[0]]) * 0.7
        got = np.asarray(planner.trace_path(jnp.asarray(field), jnp.asarray(agent, jnp.float32), 30))
        r, c = int(np.round(agent[1])), int(np.round(agent[0]))
        want = []
        for _ in range(30):
            nb = [(field[min(max(r + dr, 0), H - 1), min(max(c + dc, 0), W - 1)], min(max(r + dr, 0), H - 1),
                   min(max(c + dc, 0), W - 1)) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
            _, r, c = min(nb, key=lambda t: t[0])
            want.append((c, r))
        assert got.shape == (30, 2) and [tuple(p) for p in got.tolist()] == want, i
    # the policy draws the default 40 cells
    assert planner.trace_path(jnp.asarray(field), jnp.asarray(agent, jnp.float32)).shape == (40, 2)
