"""``snmap bench``: speed of snmap's stages against references measured in the same run."""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from experiments.progress import Progress
from sncore.fields import check_range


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


def _record_observations(env, policy, n_episodes: int, steps: int, seed: int):
    """Observations [steps, n, ...] of n episodes driven by the JAX policy (the reference is fed
    the same ones), plus the first observations [n, ...] for ``init``."""
    import jax

    keys = jax.random.split(jax.random.PRNGKey(seed), n_episodes)

    def one(key):
        st = env.reset(key)
        ps = policy.init(policy.params, st.obs, st.pipeline_state)

        def body(c, _):
            st, ps = c
            ps, a = policy.act(policy.params, ps, st.obs, st.pipeline_state)
            st2 = env.step(st, a)
            return (st2, ps), st.obs

        _, obs = jax.lax.scan(body, (st, ps), None, length=steps)
        return st.obs, obs

    first, obs = jax.jit(jax.vmap(one))(keys)
    obs = jax.tree_util.tree_map(lambda x: np.swapaxes(np.asarray(x), 0, 1), obs)  # [steps, n, ...]
    return jax.tree_util.tree_map(np.asarray, first), obs


def _tile(tree, b: int, axis: int):
    import jax

    return jax.tree_util.tree_map(lambda x: np.take(x, np.arange(b) % x.shape[axis], axis=axis), tree)


def bench_policy(env, batches, steps: int, seed: int = 0, ref_episodes: int = 2):
    """Episode-steps/s of the batched SocialNav-Map step (vmapped, sharded over the devices)
    against ``experiments/reference.py`` stepping the same observations one episode at a time."""
    import jax
    from jax.sharding import Mesh, PartitionSpec

    from experiments.methods import method_registry
    from experiments.reference import ReferencePolicy
    from sncore import policy as snm
    from sncore.eikonal import parallel_vmap

    pol = method_registry()["socialnav_map"](env)
    cfg = pol.params
    n_rec = min(8, max(batches))
    first, obs = _record_observations(env, pol, n_rec, steps, seed)

    # reference: per episode, per step, in Python
    t0 = time.perf_counter()
    n_ref = 0
    for e in range(min(ref_episodes, n_rec)):
        ref = ReferencePolicy(cfg.shapes, jax.tree_util.tree_map(lambda x: np.asarray(x).item(), cfg.hyper))
        ref.reset(jax.tree_util.tree_map(lambda x: x[e], first))
        for t in range(steps):
            ref.step(jax.tree_util.tree_map(lambda x: x[t, e], obs))
            n_ref += 1
    ref_rate = n_ref / (time.perf_counter() - t0)

    rows = []
    n_dev = len(jax.devices())
    for b in batches:
        d = n_dev if b % n_dev == 0 else 1

        def run_all(f0, ob):
            # off the CPU the solver's loops batch natively (as in the lockstep pool)
            with parallel_vmap(jax.default_backend() != "cpu"):
                ps = jax.vmap(lambda o: snm.init(cfg, o))(f0)

                def body(ps, o):
                    ps, a, _ = jax.vmap(lambda p, oo: snm.act(cfg, p, oo))(ps, o)
                    return ps, a

                return jax.lax.scan(body, ps, ob)[1]

        if d > 1:
            mesh = Mesh(np.array(jax.devices()[:d]), ("b",))
            fn = jax.jit(jax.shard_map(run_all, mesh=mesh, in_specs=(PartitionSpec("b"), PartitionSpec(None, "b")),
                                       out_specs=PartitionSpec(None, "b"), check_vma=False))
        else:
            fn = jax.jit(run_all)
        f0, ob = _tile(first, b, 0), _tile(obs, b, 1)
        fn(f0, ob).block_until_ready()  # compile
        t = time.perf_counter()
        fn(f0, ob).block_until_ready()
        rate = b * steps / (time.perf_counter() - t)
        rows.append({"batch": b, "jax_steps_per_s": round(rate, 1), "reference_steps_per_s": round(ref_rate, 2),
                     "ratio": round(rate / ref_rate, 2)})
    return rows


def bench_end_to_end(env, batches, steps: int, seed: int = 0, pools=("serial", "lockstep")):
    """Useful episode-steps/s (steps of unfinished episodes) of simulator + SocialNav-Map through
    the episode pool, for each pool: ``b`` slots running 2 b episodes capped at ``steps`` steps
    each. Compile time = first run - second run of the same call; peak RSS of the process so far."""
    import dataclasses
    import resource

    import jax

    from envs.env import SocialNavEnv
    from envs.rollout import run_episodes
    from experiments.methods import method_registry
    from experiments.points import episode_keys

    env = SocialNavEnv(dataclasses.replace(env.cfg, max_steps=steps))
    pol = method_registry()["socialnav_map"](env)
    rows = []
    for b in batches:
        keys = episode_keys(seed, 2 * b)
        for pool in pools:
            times = []
            for _ in range(2):
                t = time.perf_counter()
                out = run_episodes(env, pol, keys, slots=b, pool=pool)
                times.append(time.perf_counter() - t)
            useful = int(out["steps"].sum())
            rows.append({"batch": b, "pool": pool, "episodes": 2 * b, "useful_steps": useful,
                         "steps_per_s": round(useful / times[1], 1), "compile_s": round(times[0] - times[1], 1),
                         "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                         "devices": len(jax.devices())})
    return rows


def run(args) -> int:
    import jax

    batches = _positive_list(args.batch, "--batch", 1, 4096)
    check_range("--repeats", args.repeats, 1, 100)
    check_range("--steps", args.steps, 1, 10000)
    targets = ["policy", "end_to_end", "eikonal"] if args.target == "all" else [args.target]
    pools = [p for p in args.pool.split(",") if p]
    if not pools or any(p not in ("serial", "lockstep") for p in pools):
        raise ValueError(f"--pool must list serial and/or lockstep; got {args.pool!r}")
    doc = {"meta": {"devices": len(jax.devices()), "jax": jax.__version__, "machine": platform.machine(),
                    "processor": platform.processor(), "cpus": os.cpu_count(), "seed": args.seed,
                    "steps": args.steps, "preset": args.preset}}
    env = None
    if "policy" in targets or "end_to_end" in targets:
        from envs.config import preset
        from envs.env import SocialNavEnv

        env = SocialNavEnv(preset(args.preset))
    if "policy" in targets:
        doc["policy"] = rows = bench_policy(env, batches, args.steps, seed=args.seed)
        print(f"\nPolicy step (SocialNav-Map), preset {args.preset}, {len(jax.devices())} device(s)")
        print("| batch | jax episode-steps/s | reference episode-steps/s | ratio |\n|---|---|---|---|")
        for r in rows:
            print(f"| {r['batch']} | {r['jax_steps_per_s']:.1f} | {r['reference_steps_per_s']:.2f} | {r['ratio']:.1f} |")
    if "end_to_end" in targets:
        doc["end_to_end"] = rows = bench_end_to_end(env, batches, args.steps, seed=args.seed, pools=pools)
        print(f"\nEnd to end (simulator + SocialNav-Map, episode pool), {len(jax.devices())} device(s)")
        print("| slots | pool | episodes | useful episode-steps/s | ratio to serial | compile s | peak RSS MB |\n"
              "|---|---|---|---|---|---|---|")
        ser = {r["batch"]: r["steps_per_s"] for r in rows if r["pool"] == "serial"}
        for r in rows:
            ratio = f"{r['steps_per_s'] / ser[r['batch']]:.2f}" if r["batch"] in ser else "-"
            print(f"| {r['batch']} | {r['pool']} | {r['episodes']} | {r['steps_per_s']:.1f} | {ratio} | "
                  f"{r['compile_s']:.1f} | {r['peak_rss_mb']:.0f} |")
    if "eikonal" in targets:
        sizes = _positive_list(args.sizes, "--sizes", 8, 4096)
        eb = max(batches)
        doc["eikonal"] = rows = bench_eikonal(sizes, eb, seed=args.seed, repeats=args.repeats)
        print(f"\nEikonal, batch {eb}, {len(jax.devices())} XLA host device(s), "
              f"{platform.processor() or platform.machine()}")
        print("| grid | jax ms/grid | skfmm ms/grid | ratio jax/skfmm |")
        print("|---|---|---|---|")
        for r in rows:
            print(f"| {r['size']}x{r['size']} | {r['jax_ms_per_grid']:.3f} | "
                  f"{r['skfmm_ms_per_grid']:.3f} | {r['ratio']:.3f} |")
    if args.json:
        from experiments.files import write_json

        write_json(args.json, doc)
    return 0


def _positive_list(text: str, name: str, lo: int, hi: int):
    try:
        vals = [int(v) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{name} must be comma-separated integers; got {text!r}") from None
    if not vals or any(v < lo or v > hi for v in vals):
        raise ValueError(f"{name} must list integers in [{lo}, {hi}]; got {text!r}")
    return vals


def add_parser(sub):
    p = sub.add_parser("bench", help="benchmarks against references measured in the same run",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("target", nargs="?", default="all", choices=["all", "policy", "end_to_end", "eikonal"],
                   help="what to benchmark (all: policy, end_to_end and eikonal)")
    p.add_argument("--batch", default="1,16,64,256",
                   help="comma-separated batch sizes (eikonal: grids per call, the largest)")
    p.add_argument("--steps", type=int, default=100, help="policy steps per episode (policy, end_to_end)")
    p.add_argument("--preset", default="socialnav_map", help="benchmark preset of the environment")
    p.add_argument("--sizes", default="120,200,240,400", help="comma-separated grid sizes (cells), eikonal")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pool", default="serial,lockstep", help="episode pools to compare, end_to_end")
    p.add_argument("--repeats", type=int, default=3, help="timed batched calls (best is kept), eikonal")
    p.add_argument("--json", default=None, help="write results to this JSON file")
    p.set_defaults(func=run)
