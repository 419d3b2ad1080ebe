"""The Eikonal solver against scikit-fmm, closed-form geometry and itself (warm vs cold)."""

import os
import subprocess
import sys

import numpy as np
import pytest
import skfmm

import jax
import jax.numpy as jnp

from experiments.bench import door_map
from sncore.eikonal import (UNREACHABLE, distance_field, distance_field_batch, parallel_vmap,
                            distance_field_warm, reachable)

H, W = 40, 56  # one small non-square shape for most tests: one compile


def skfmm_ref(free, source):
    """skfmm order-1 distances with masked blocked cells; (values, reachable mask)."""
    phi = np.ma.MaskedArray(np.where(source & free, 0.0, 1.0), mask=~free)
    d = skfmm.distance(phi, dx=1.0, order=1)
    m = ~np.ma.getmaskarray(d)
    return np.where(m, d.data, UNREACHABLE), m


def random_blocks(rng, h, w):
    free = rng.random((h, w)) > 0.3
    src = np.zeros((h, w), bool)
    src[h // 2, w // 2] = True
    free[h // 2, w // 2] = True
    return free, src


def corridors(rng, h, w):
    free = np.zeros((h, w), bool)
    for r in range(2, h - 2, 6):
        free[r:r + 2, 1:-1] = True  # horizontal corridors 2 cells wide
    for k, r in enumerate(range(2, h - 8, 6)):
        c = 2 if k % 2 == 0 else w - 4
        free[r:r + 8, c:c + 2] = True  # alternate connectors: a zig-zag
    src = np.zeros((h, w), bool)
    src[2, 2:5] = True  # several source cells
    return free, src


def maze(rng, h, w):
    """Recursive-backtracker maze on a cell lattice of pitch 2 (1-cell corridors)."""
    free = np.zeros((h, w), bool)
    ch, cw = (h - 1) // 2, (w - 1) // 2
    seen = np.zeros((ch, cw), bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    free[1, 1] = True
    while stack:
        y, x = stack[-1]
        nbrs = [(y + dy, x + dx) for dy, dx in ((1, 0), (-1, 0), (0, 1), (0, -1))
                if 0 <= y + dy < ch and 0 <= x + dx < cw and not seen[y + dy, x + dx]]
        if not nbrs:
            stack.pop()
            continue
        ny, nx = nbrs[rng.integers(len(nbrs))]
        seen[ny, nx] = True
        free[2 * ny + 1, 2 * nx + 1] = True
        free[y + ny + 1, x + nx + 1] = True
        stack.append((ny, nx))
    src = np.zeros((h, w), bool)
    src[1, 1] = True
    return free, src


def pockets(rng, h, w):
    free, src = door_map(rng, h, w, n_walls=3)
    # a closed box: its inside is cut off from everything
    free[5:15, 5:5 + 12] = False
    free[7:13, 7:15] = True
    src[:] = False
    src[h - 3, w - 3] = True
    free[h - 3, w - 3] = True
    return free, src


GENERATORS = {
    "doors": lambda rng, h, w: door_map(rng, h, w, n_walls=int(rng.integers(2, 6))),
    "blocks": random_blocks,
    "corridors": corridors,
    "maze": maze,
    "pockets": pockets,
}


@pytest.fixture(scope="module")
def random_maps():
    rng = np.random.default_rng(1234)
    maps = []
    for name, gen in GENERATORS.items():
        for _ in range(6):
            maps.append((name,) + gen(rng, H, W))
    return maps


@pytest.fixture(scope="module")
def solved(random_maps):
    free = np.stack([m[1] for m in random_maps])
    src = np.stack([m[2] for m in random_maps])
    return np.asarray(distance_field_batch(free, src, max_rounds=200))


def test_matches_skfmm_order1(random_maps, solved):
    for k, (name, free, src) in enumerate(random_maps):
        ref, ref_reach = skfmm_ref(free, src)
        got = solved[k]
        assert np.array_equal(np.asarray(reachable(got)), ref_reach), name
        assert np.all(got[~ref_reach] == UNREACHABLE), name
        err = np.abs(got[ref_reach] - ref[ref_reach]).max()
        assert err <= 0.01, (name, err)


def test_maps_are_nontrivial(random_maps, solved):
    # guard against generators that make the comparison vacuous
    assert any((~np.asarray(reachable(s)) & f).any() for (_, f, _), s in zip(random_maps, solved))
    assert max(s[np.asarray(reachable(s))].max() for s in solved) > 100  # the maze winds


def test_free_space_vs_euclidean():
    n = 121
    free = np.ones((n, n), bool)
    src = np.zeros((n, n), bool)
    src[60, 60] = True
    d = np.asarray(distance_field(free, src))
    yy, xx = np.mgrid[:n, :n]
    exact = np.hypot(yy - 60, xx - 60)
    err = d - exact
    assert np.abs(err).max() <= 1.6
    far = exact > 50
    assert (np.abs(err[far]) / exact[far]).max() <= 0.025
    # first-order upwind overestimates off the axes and is exact along them
    assert np.allclose(d[60, :], np.abs(np.arange(n) - 60), atol=1e-4)


def test_tiny_known_answers():
    free = np.ones((3, 3), bool)
    src = np.zeros((3, 3), bool)
    src[0, 0] = True
    d = np.asarray(distance_field(free, src))
    assert d[0, 1] == pytest.approx(1.0) and d[1, 0] == pytest.approx(1.0)
    # Godunov at (1,1) from a = b = 1: (2 + sqrt(2)) / 2
    assert d[1, 1] == pytest.approx((2 + np.sqrt(2)) / 2, abs=1e-5)
    # a wall with no door: the far side is unreachable
    free2 = np.ones((4, 5), bool)
    free2[:, 2] = False
    src2 = np.zeros((4, 5), bool)
    src2[1, 0] = True
    d2 = np.asarray(distance_field(free2, src2))
    assert np.all(d2[:, 2:] == UNREACHABLE)
    assert d2[1, 1] == pytest.approx(1.0)


def test_warm_start_equals_cold(random_maps, solved):
    rng = np.random.default_rng(7)
    warm = jax.jit(lambda f, s, pf, pfr, ps: distance_field_warm(f, s, pf, pfr, ps, max_rounds=200,
                                                                 return_rounds=True))
    cold = jax.jit(lambda f, s: distance_field(f, s, max_rounds=200))
    for k, (name, free, src) in enumerate(random_maps[::3]):
        prev = solved[3 * k]
        new_free = free.copy()
        ys, xs = rng.integers(0, H, 25), rng.integers(0, W, 25)
        new_free[ys, xs] = ~new_free[ys, xs]  # random insertions and removals
        if k % 2:  # a new obstacle blob on the source's path
            y, x = np.argwhere(free)[rng.integers(free.sum())]
            new_free[max(0, y - 2):y + 3, max(0, x - 2):x + 3] = False
        got, _ = warm(new_free, src, prev, free, src)
        want = cold(new_free, src)
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), atol=1e-4, err_msg=name)
    # unchanged map: zero rounds, same field
    got, rounds = warm(random_maps[0][1], random_maps[0][2], solved[0], random_maps[0][1],
                       random_maps[0][2])
    assert int(rounds) == 0
    np.testing.assert_array_equal(np.asarray(got), solved[0])


def test_naive_warm_start_would_be_wrong(random_maps, solved):
    # The reset rule matters: sweeping the old field after adding an obstacle on
    # the path leaves values that are too small. The solver must not do that.
    free = np.ones((H, W), bool)
    src = np.zeros((H, W), bool)
    src[20, 5] = True
    old = np.asarray(distance_field(free, src))
    new_free = free.copy()
    new_free[5:35, 20] = False  # a wall across the path
    from sncore.eikonal import sweep_solve
    naive, _ = sweep_solve(jnp.asarray(new_free), jnp.asarray(src), jnp.asarray(old), jnp.bool_(True),
                      200, 1e-4)  # sweep from the old field without the reset
    naive = np.asarray(naive)
    good = np.asarray(distance_field_warm(new_free, src, old, free, src))
    cold = np.asarray(distance_field(new_free, src))
    assert np.abs(naive - cold)[new_free].max() > 1.0
    np.testing.assert_allclose(good, cold, atol=1e-4)


def test_batch_equals_loop_and_vmap(random_maps, solved):
    single = jax.jit(lambda f, s: distance_field(f, s, max_rounds=200))
    for k in range(0, len(random_maps), 5):
        _, free, src = random_maps[k]
        np.testing.assert_array_equal(np.asarray(single(free, src)), solved[k])
    free = np.stack([m[1] for m in random_maps[:5]])
    src = np.stack([m[2] for m in random_maps[:5]])
    vm = jax.jit(jax.vmap(lambda f, s: distance_field(f, s, max_rounds=200)))(free, src)
    np.testing.assert_array_equal(np.asarray(vm), solved[:5])
    # odd batch sizes are padded across devices and give the same answer
    odd = distance_field_batch(free[:3], src[:3], max_rounds=200)
    np.testing.assert_array_equal(np.asarray(odd), solved[:3])
    # the GPU layout: the grids' loops batched natively (each grid runs to the slowest's count)
    par = distance_field_batch(free, src, max_rounds=200, parallel=True)
    np.testing.assert_array_equal(np.asarray(par), solved[:5])
    with parallel_vmap():
        vp = jax.jit(jax.vmap(lambda f, s: distance_field(f, s, max_rounds=200, return_rounds=True)))(free, src)
    np.testing.assert_array_equal(np.asarray(vp[0]), solved[:5])
    assert np.asarray(vp[1]).min() < np.asarray(vp[1]).max()  # grids that need different round counts
    # and it is really another program: no grid-by-grid call is left in it (fresh functions: a
    # traced function is cached by identity)
    seq = str(jax.make_jaxpr(jax.vmap(lambda f, s: distance_field(f, s)))(free, src))
    with parallel_vmap():
        nat = str(jax.make_jaxpr(jax.vmap(lambda f, s: distance_field(f, s)))(free, src))
    assert "custom_vmap_call" in seq and "custom_vmap_call" not in nat


@pytest.mark.parametrize("max_rounds", [64, 2])
def test_skipping_the_sweeps_of_a_converged_field_changes_no_bit(random_maps, max_rounds):
    """The solve stops sweeping once the field is a fixed point of the update: field and round
    count are bit for bit those of sweeping on until two quiet pairs (or the round cap), on
    every map kind and on door maps, from cold and from a warm (partly kept) start."""
    from sncore.eikonal import is_fixed_point, sweep_solve

    def solve(free, src, init, skip):
        return sweep_solve(free, src, init, jnp.bool_(True), max_rounds, 1e-4, skip_fixed=skip)

    run = jax.jit(jax.vmap(solve, in_axes=(0, 0, 0, None)), static_argnums=3)
    rng = np.random.default_rng(8)
    doors = [door_map(rng, H, W) for _ in range(8)]
    free = np.stack([m[1] for m in random_maps] + [d[0] for d in doors])
    src = np.stack([m[2] for m in random_maps] + [d[1] for d in doors])
    cold = np.full(free.shape, UNREACHABLE, np.float32)
    ref, ref_rounds = run(free, src, cold, False)
    # a warm start: the converged field, kept below a threshold (an upper bound, as in _warm)
    warm = np.where(np.asarray(ref) < 10.0, np.asarray(ref), UNREACHABLE).astype(np.float32)
    for init in (cold, warm):
        want, want_rounds = run(free, src, init, False)
        got, got_rounds = run(free, src, init, True)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
        np.testing.assert_array_equal(np.asarray(got_rounds), np.asarray(want_rounds))
    if max_rounds == 64:  # the skip is taken: most converged fields are exact fixed points
        floor = np.where(free, 0.0, UNREACHABLE).astype(np.float32)
        fixed = np.asarray(jax.vmap(is_fixed_point)(ref, floor))
        assert fixed.mean() > 0.8


def test_the_fixed_point_test_agrees_with_one_more_round_of_sweeps(random_maps, solved):
    """``is_fixed_point`` says True exactly when another round of sweeps would leave the field
    unchanged, bit for bit: on converged fields, and after raising one reachable cell by one
    ulp, by 1e-3 or by half a cell (each must be swept back down)."""
    from sncore.eikonal import is_fixed_point, sweep_solve

    one_round = jax.jit(jax.vmap(lambda f, s, u: sweep_solve(f, s, u, jnp.bool_(True), 1, 0.0, skip_fixed=False)[0]))
    check = jax.jit(jax.vmap(is_fixed_point))
    free = np.stack([m[1] for m in random_maps])
    src = np.stack([m[2] for m in random_maps])
    floor = np.where(free, 0.0, UNREACHABLE).astype(np.float32)
    rng = np.random.default_rng(9)
    fields = [solved.astype(np.float32)]
    for bump in ("ulp", 1e-3, 0.5):
        u = solved.astype(np.float32).copy()
        for k in range(len(u)):
            cells = np.argwhere(reachable(u[k]) & free[k] & ~src[k])
            r, c = cells[rng.integers(len(cells))]
            u[k, r, c] = np.nextafter(u[k, r, c], np.float32(np.inf)) if bump == "ulp" else u[k, r, c] + bump
        fields.append(u)
    for u in fields:
        unchanged = np.all(np.asarray(one_round(free, src, u)) == u, axis=(1, 2))
        np.testing.assert_array_equal(np.asarray(check(u, floor)), unchanged)
    assert np.asarray(check(fields[0], floor)).mean() > 0.8 and not np.asarray(check(fields[1], floor)).any()


def test_compiles_once_per_shape():
    traces = []

    @jax.jit
    def f(free, src):
        traces.append(free.shape)
        return distance_field(free, src)

    rng = np.random.default_rng(3)
    for _ in range(3):
        f(*door_map(rng, 24, 30))
    assert len(traces) == 1
    f(*door_map(rng, 30, 24))
    assert len(traces) == 2


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="one shape"):
        distance_field(np.ones((4, 5), bool), np.ones((5, 4), bool))
    with pytest.raises(ValueError, match=r"bool\[B, H, W\]"):
        distance_field_batch(np.ones((4, 5), bool), np.ones((4, 5), bool))


def test_no_nan_with_nothing_reachable():
    d = np.asarray(distance_field(np.zeros((6, 7), bool), np.zeros((6, 7), bool)))
    assert np.all(d == UNREACHABLE)
    d = np.asarray(distance_field(np.ones((6, 7), bool), np.zeros((6, 7), bool)))
    assert np.all(d == UNREACHABLE) and np.isfinite(d).all()


def test_a_point_source_on_a_free_grid_is_solved_in_one_round_of_the_four_directions():
    """Fast sweeping's known property (Zhao 2005): with no obstacle, one Gauss-Seidel sweep in each
    of the four directions gives a point source's exact first-order field, wherever the source
    is (each quadrant's characteristics are straight lines that one direction follows). The solver
    then runs one more pair, sees no change and stops on its fixed-point test: 2 rounds, corners,
    edges and inside alike. A solver that dropped a direction (the same shear twice) still reaches
    the same field after enough rounds, which only this count sees."""
    h, w = 11, 17
    pts = [(0, 0), (0, w - 1), (h - 1, 0), (h - 1, w - 1), (5, 8), (0, 7), (10, 3), (4, 0), (2, 16), (7, 11)]
    src = np.zeros((len(pts), h, w), bool)
    for i, (r, c) in enumerate(pts):
        src[i, r, c] = True
    free = np.ones((h, w), bool)
    u, rounds = jax.jit(jax.vmap(lambda s: distance_field(jnp.asarray(free), s, return_rounds=True)))(src)
    np.testing.assert_array_equal(np.asarray(rounds), 2)
    for i in range(len(pts)):
        np.testing.assert_allclose(np.asarray(u[i]), skfmm_ref(free, src[i])[0], atol=1e-4)


def test_bad_grids_are_refused_by_name_and_one_cell_wide_grids_are_solved():
    """A grid that is not 2-D, a source of another shape or an empty side is refused in one line
    that names the field and the shapes (each entry point: the solver, its warm start, the batch);
    grids one cell wide or high, and a single cell, are valid and get their known distances."""
    one = r"^free and source must be bool\[\.\.\., H, W\] of one shape; got "
    empty = r"^free must have H >= 1 and W >= 1; got "
    ok = np.ones((4, 5), bool)
    cases = [(np.ones(5, bool), np.ones(5, bool), one + r"\(5,\) and \(5,\)$"),
             (ok, np.ones((4, 6), bool), one + r"\(4, 5\) and \(4, 6\)$"),
             (np.ones((4, 0), bool), np.ones((4, 0), bool), empty + r"\(4, 0\)$"),
             (np.ones((0, 4), bool), np.ones((0, 4), bool), empty + r"\(0, 4\)$")]
    for free, src, msg in cases:
        with pytest.raises(ValueError, match=msg):
            distance_field(free, src)
        with pytest.raises(ValueError, match=msg):  # the new map, then the previous one
            distance_field_warm(free, src, np.zeros(free.shape, np.float32), free, src)
        with pytest.raises(ValueError, match=msg):
            distance_field_warm(ok, ok, np.zeros(ok.shape, np.float32), free, src)
    with pytest.raises(ValueError, match=empty + r"\(2, 3, 0\)$"):
        distance_field_batch(np.ones((2, 3, 0), bool), np.ones((2, 3, 0), bool))
    with pytest.raises(ValueError, match=r"^free must be bool\[B, H, W\]; got shape \(4, 5\)$"):
        distance_field_batch(ok, ok)
    for h, w in ((1, 6), (6, 1), (1, 1)):
        src = np.zeros((h, w), bool)
        src[0, 0] = True
        d = np.asarray(distance_field(np.ones((h, w), bool), src))
        np.testing.assert_allclose(d, np.add.outer(np.arange(h), np.arange(w)).astype(np.float32), atol=1e-5)


def test_warm_start_after_the_source_moved_equals_cold_in_both_batch_layouts(random_maps, solved):
    """The source moves and its old cell stays free: the distances that ran through the old
    source must be raised too (the warm start resets every value not below the old source's
    0, i.e. all of them), not only those behind newly blocked cells. Under vmap grid by grid and
    with the loops batched natively (``parallel_vmap``, the GPU layout): the cold solve's field."""
    rng = np.random.default_rng(11)
    picks = list(range(0, len(random_maps), 4))
    free = np.stack([random_maps[k][1] for k in picks])
    src = np.stack([random_maps[k][2] for k in picks])
    prev = solved[picks]
    moved = np.zeros_like(src)
    for i in range(len(picks)):
        cells = np.argwhere(np.asarray(reachable(prev[i])) & ~src[i])
        r, c = cells[rng.integers(len(cells))]
        moved[i, r, c] = True

    def warm(f, s, pf, pfr, ps):
        return distance_field_warm(f, s, pf, pfr, ps, max_rounds=200)

    cold = np.asarray(jax.jit(jax.vmap(lambda f, s: distance_field(f, s, max_rounds=200)))(free, moved))
    seq = np.asarray(jax.jit(jax.vmap(warm))(free, moved, prev, free, src))
    with parallel_vmap():
        par = np.asarray(jax.jit(jax.vmap(warm))(free, moved, prev, free, src))
    np.testing.assert_allclose(seq, cold, atol=1e-4)
    np.testing.assert_array_equal(par, seq)
    assert np.all(seq[src] > 0.5)  # the old sources are sources no more


def test_batches_that_the_devices_do_not_divide_are_padded_on_three_devices(random_maps, solved, tmp_path):
    """Three host devices (a fresh process: the count is fixed when jax starts): batches of 1, 4
    and 5 grids are padded up to a multiple of 3 with empty grids, split and cut back, and each
    grid gets the field it gets alone (this process has 2 devices, where every odd batch needs
    the same one pad grid, so only a third device tells a wrong pad from the right one)."""
    free = np.stack([m[1] for m in random_maps[:5]])
    src = np.stack([m[2] for m in random_maps[:5]])
    code = ("import sys, numpy as np, jax; from sncore.eikonal import distance_field_batch; "
            "d = np.load(sys.argv[1]); assert len(jax.local_devices()) == 3; "
            "np.savez(sys.argv[1], **{str(b): np.asarray(distance_field_batch(d['free'][:b], d['src'][:b], "
            "max_rounds=200)) for b in (1, 4, 5)})")
    path = tmp_path / "grids.npz"
    np.savez(path, free=free, src=src)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=3", JAX_PLATFORMS="cpu")
    run = subprocess.run([sys.executable, "-c", code, str(path)], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    got = np.load(path)
    for b in (1, 4, 5):
        np.testing.assert_array_equal(got[str(b)], solved[:b], err_msg=str(b))
