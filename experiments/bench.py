"""``snmap bench``: speed of snmap's stages against references measured in the same run."""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from experiments.progress import Progress


def door_map(rng: np.random.Generator, h: int, w: int | None = None, n_walls: int = 4,
             door: int | None = None):
    """Random full-length walls, each with one door, and one source cell in free space.

    Returns (free bool[H, W], source bool[H, W]). Door width defaults to
    min(H, W) / 12 cells (at least 3).
    """
    w = h if w is None else w
    door = max(3, min(h, w) // 12) if door is None else door
    free = np.ones((h, w), bool)
    for _ in range(n_walls):
        if rng.random() < 0.5:
            c = rng.integers(1, w - 1)
            free[:, c] = False
            d0 = rng.integers(0, max(1, h - door))
            free[d0:d0 + door, c] = True
        else:
            r = rng.integers(1, h - 1)
            free[r, :] = False
            d0 = rng.integers(0, max(1, w - door))
            free[r, d0:d0 + door] = True
    source = np.zeros((h, w), bool)
    ys, xs = np.nonzero(free)
    k = rng.integers(len(ys))
    source[ys[k], xs[k]] = True
    return free, source


def _positive_ints(text: str, name: str):
    try:
        vals = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{name} must be comma-separated integers; got {text!r}") from None
    if not vals or any(v < 8 or v > 4096 for v in vals):
        raise ValueError(f"{name} must list sizes in [8, 4096]; got {text!r}")
    return vals


def bench_eikonal(sizes, batch: int, seed: int = 0, repeats: int = 3):
    """Time ``distance_field_batch`` against ``skfmm.distance`` on the same door maps.

    Returns a list of dicts {size, batch, jax_ms_per_grid, skfmm_ms_per_grid, ratio,
    max_abs_diff_vs_skfmm_order1}. JAX time: best of ``repeats`` batched calls after
    a compile call; skfmm: default order (2), one process, one grid after another.
    """
    import jax
    import skfmm

    from sncore.eikonal import distance_field_batch, reachable

    rows = []
    with Progress(len(sizes), "bench eikonal") as bar:
        for n in sizes:
            rng = np.random.default_rng(seed + n)
            maps = [door_map(rng, n) for _ in range(batch)]
            free = np.stack([m[0] for m in maps])
            src = np.stack([m[1] for m in maps])
            fj, sj = jax.device_put(free), jax.device_put(src)
            out = distance_field_batch(fj, sj).block_until_ready()  # compile
            best = np.inf
            for _ in range(repeats):
                t = time.perf_counter()
                out = distance_field_batch(fj, sj).block_until_ready()
                best = min(best, time.perf_counter() - t)
            jax_ms = best / batch * 1e3

            phis = [np.ma.MaskedArray(np.where(s, 0.0, 1.0), mask=~f) for f, s in maps]
            t = time.perf_counter()
            for phi in phis:
                skfmm.distance(phi, dx=1.0)
            sk_ms = (time.perf_counter() - t) / batch * 1e3

            # Same discrete system as order 1: report the agreement on a few grids.
            out = np.asarray(out)
            diff = 0.0
            for k in range(min(batch, 8)):
                ref = skfmm.distance(phis[k], dx=1.0, order=1)
                m = ~np.ma.getmaskarray(ref) & np.asarray(reachable(out[k]))
                diff = max(diff, float(np.abs(out[k][m] - ref.data[m]).max()))
            rows.append({"size": n, "batch": batch, "jax_ms_per_grid": round(jax_ms, 4),
                         "skfmm_ms_per_grid": round(sk_ms, 4), "ratio": round(jax_ms / sk_ms, 4),
                         "max_abs_diff_vs_skfmm_order1": diff})
            bar.update()
    return rows


def run(args) -> int:
    import jax

    if args.target == "eikonal":
        sizes = _positive_ints(args.sizes, "--sizes")
        if not 1 <= args.batch <= 4096:
            raise ValueError(f"--batch must be in [1, 4096]; got {args.batch}")
        if not 1 <= args.repeats <= 100:
            raise ValueError(f"--repeats must be in [1, 100]; got {args.repeats}")
        rows = bench_eikonal(sizes, args.batch, seed=args.seed, repeats=args.repeats)
        print(f"\nEikonal, batch {args.batch}, {len(jax.devices())} XLA host device(s), "
              f"{platform.processor() or platform.machine()}")
        print("| grid | jax ms/grid | skfmm ms/grid | ratio jax/skfmm |")
        print("|---|---|---|---|")
        for r in rows:
            print(f"| {r['size']}x{r['size']} | {r['jax_ms_per_grid']:.3f} | "
                  f"{r['skfmm_ms_per_grid']:.3f} | {r['ratio']:.3f} |")
        if args.json:
            meta = {"devices": len(jax.devices()), "jax": jax.__version__,
                    "machine": platform.machine(), "seed": args.seed}
            with open(args.json, "w") as fh:
                json.dump({"eikonal": rows, "meta": meta}, fh, indent=2)
        return 0
    raise ValueError(f"unknown bench target {args.target!r}; allowed: eikonal")


def add_parser(sub):
    p = sub.add_parser("bench", help="benchmarks against references measured in the same run",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("target", choices=["eikonal"], help="what to benchmark")
    p.add_argument("--sizes", default="120,200,240,400", help="comma-separated grid sizes (cells)")
    p.add_argument("--batch", type=int, default=256, help="grids per batched call")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeats", type=int, default=3, help="timed batched calls (best is kept)")
    p.add_argument("--json", default=None, help="write results to this JSON file")
    p.set_defaults(func=run)
