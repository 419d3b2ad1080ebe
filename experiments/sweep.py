"""``snmap sweep``: SocialNav-Map over an r_human x alpha grid, every point on the same episodes.

Each point is written as it finishes (``DIR/sweep.csv`` rewritten atomically, its per-episode
metrics in ``DIR/points/``), so a killed sweep rerun with the same arguments skips the finished
points. ``DIR/sweep.json`` holds the run's configuration: a rerun whose configuration differs
is refused, naming the field. Hyperparameters are traced: the grid compiles once.
At the end: the Final Score as a heatmap and a 3-D surface (``final_heatmap.png``,
``final_surface.png``, best point marked, like the paper's Figure 4) and the best point's
paired difference from the paper's choice (r_human 0.25 m, alpha 0.5) in ``best.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import pathlib
import zlib

import numpy as np

from experiments.progress import Progress
from experiments.stats import METRICS

PAPER_POINT = (0.25, 0.5)


def parse_range(text: str, name: str, lo: float, hi: float):
    """'a:b:step' (inclusive) or 'v1,v2,...' -> sorted values, each in [lo, hi]."""
    try:
        if ":" in text:
            a, b, st = (float(x) for x in text.split(":"))
            if st <= 0 or b < a:
                raise ValueError
            vals = list(np.round(np.arange(a, b + st / 2, st), 6))
        else:
            vals = [round(float(x), 6) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{name} must be start:stop:step (step > 0) or a comma list; got {text!r}") from None
    if not vals or len(vals) > 200 or any(v < lo or v > hi for v in vals):
        raise ValueError(f"{name} must list 1-200 values in [{lo}, {hi}]; got {text!r}")
    return sorted(set(float(v) for v in vals))


def _key(r, a):
    return f"r{r:.4f}_a{a:.4f}"


def _write_csv(path, rows):
    from experiments.files import write_text

    cols = ["r_human", "alpha"] + [f"{k}{s}" for k in METRICS for s in ("", "_lo", "_hi")]
    lines = [",".join(cols)]
    for r in sorted(rows, key=lambda r: (r["r_human"], r["alpha"])):
        lines.append(",".join(f"{r[c]:.6g}" for c in cols))
    write_text(path, "\n".join(lines) + "\n")


def _read_rows(out: pathlib.Path):
    """The finished points in ``out/points``: {key: arrays}. A run killed while writing leaves a
    ``.tmp.npz`` behind (never a point); a file that does not load (truncated, another layout)
    is named on stderr and recomputed."""
    import sys
    import zipfile

    rows = {}
    for f in sorted((out / "points").glob("*.npz")):
        if f.name.endswith(".tmp.npz"):
            continue
        try:
            with np.load(f) as z:
                d = {k: z[k] for k in z.files}
            if not {"r_human", "alpha", *METRICS} <= set(d):
                raise ValueError("missing arrays")
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            print(f"sweep: {f} does not load ({e.__class__.__name__}: {e}); it will be recomputed", file=sys.stderr)
            continue
        rows[f.stem] = d
    return rows


def read_points(out) -> dict:
    """A sweep folder's finished points as {(r_human, alpha): {metric: [E] per-episode values}}
    (every point on the same episodes, in the same order)."""
    return {(float(d["r_human"]), float(d["alpha"])): {k: np.asarray(d[k]) for k in METRICS}
            for d in _read_rows(pathlib.Path(out)).values()}


def alpha_effect(points, lo: float = 0.0, hi: float = 1.0, metric: str = "Final", seed_of=None) -> list:
    """Does alpha matter? Per r_human of a grid (``read_points``' dict; rows missing either end
    are left out): the paired difference ``metric`` at alpha ``hi`` minus at ``lo`` on the same
    episodes (``stats.paired``: mean, 95% normal interval, p), the spread of the row's point means
    (max - min over its alphas) and the number of episodes whose value differs anywhere along the
    row (0: the row is one run). Values as stored (Final a fraction). ``seed_of``: [E] seed of
    each episode (default: one seed)."""
    from experiments.stats import paired

    out = []
    for r in sorted({r for r, _ in points}):
        row = {a: points[(r, a)][metric] for (rr, a) in points if rr == r}
        if lo not in row or hi not in row:
            continue
        stack = np.stack([row[a] for a in sorted(row)])  # [alphas, E]
        so = np.zeros(stack.shape[1], np.int64) if seed_of is None else np.asarray(seed_of)
        means = stack.mean(axis=1)
        out.append({"r_human": r, "alphas": len(row), "paired": paired(row[hi], row[lo], so),
                    "spread": float(means.max() - means.min()),
                    "episodes_differ": int((stack != stack[:1]).any(axis=0).sum())})
    return out


def _row(r, a, per, seed_of):
    from experiments.stats import summarise

    row = {"r_human": r, "alpha": a}
    for k in METRICS:
        s = summarise(per[k], seed_of)
        row[k], row[k + "_lo"], row[k + "_hi"] = s["mean"], s["boot95"][0], s["boot95"][1]
    return row


def plot(rows, rs, als, out: pathlib.Path, best):
    """``figures(...)`` written to ``out``: final_heatmap.png and final_surface.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heat, surf = figures(rows, rs, als, best)
    _save(heat, out / "final_heatmap.png")
    _save(surf, out / "final_surface.png")
    plt.close("all")


def figures(rows, rs, als, best):
    """The Final Score (x100) over the r_human x alpha grid as (heatmap, 3-D surface) matplotlib
    figures, like the paper's Figure 4: ``rows`` are sweep.csv's rows (Final as a fraction), ``rs``
    and ``als`` the grid's values in order, ``best`` the (r_human, alpha) to mark; the paper's point
    is marked on the heatmap. Grid points without a row are blank."""
    import matplotlib.pyplot as plt

    Z = _grid(rows, rs, als)
    fig, ax = plt.subplots(figsize=(6, 4.4), dpi=120)
    im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis", extent=_extent(rs, als))
    ax.plot([best[1]], [best[0]], marker="*", color="red", markersize=14, label=f"best {best}")
    ax.plot([PAPER_POINT[1]], [PAPER_POINT[0]], marker="o", mfc="none", color="white", markersize=10,
            label=f"paper {PAPER_POINT}")
    ax.set_xlabel("alpha")
    ax.set_ylabel("r_human (m)")
    ax.legend(fontsize=7, loc="upper right")
    fig.colorbar(im, ax=ax, label="Final (x100)")
    ax.set_title("Final Score over r_human x alpha", fontsize=9)
    fig.tight_layout()
    heat = fig
    fig = plt.figure(figsize=(6.4, 4.8), dpi=120)
    ax = fig.add_subplot(projection="3d")
    A, R = np.meshgrid(als, rs)
    ax.plot_surface(A, R, np.nan_to_num(Z, nan=np.nanmin(Z)), cmap="viridis", edgecolor="none", alpha=0.9)
    bi = (rs.index(best[0]), als.index(best[1]))
    ax.scatter([best[1]], [best[0]], [Z[bi]], color="red", s=60, marker="*")
    ax.set_xlabel("alpha")
    ax.set_ylabel("r_human (m)")
    ax.set_zlabel("Final (x100)")
    ax.set_title("Final Score (like the paper's Figure 4)", fontsize=9)
    fig.tight_layout()
    return heat, fig


def compare_heatmaps(grids: dict, rs, als):
    """Several grids' Final (x100) side by side on one colour scale: ``grids`` maps a title to
    sweep.csv's rows (Final as a fraction); each panel marks its best point (star) and the
    paper's (circle). Grid points without a row are blank. Returns the matplotlib figure."""
    import matplotlib.pyplot as plt

    Zs = {name: _grid(rows, rs, als) for name, rows in grids.items()}
    vmin = min(np.nanmin(Z) for Z in Zs.values())
    vmax = max(np.nanmax(Z) for Z in Zs.values())
    fig, axes = plt.subplots(1, len(Zs), figsize=(5.2 * len(Zs), 4.2), dpi=110, squeeze=False)
    ext = _extent(rs, als)
    for ax, (name, Z) in zip(axes[0], Zs.items()):
        im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis", vmin=vmin, vmax=vmax, extent=ext)
        bi = np.unravel_index(np.nanargmax(Z), Z.shape)  # the first of a tie, in row-major order
        ax.plot([als[bi[1]]], [rs[bi[0]]], marker="*", color="red", markersize=14,
                label=f"best ({rs[bi[0]]:g}, {als[bi[1]]:g}): {Z[bi]:.1f}")
        ax.plot([PAPER_POINT[1]], [PAPER_POINT[0]], marker="o", mfc="none", color="white", markersize=10,
                label=f"paper {PAPER_POINT}")
        ax.set_xlabel("alpha")
        ax.set_ylabel("r_human (m)")
        ax.set_title(name, fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    fig.colorbar(im, ax=list(axes[0]), label="Final (x100)")
    return fig


def _step(v):
    return (v[1] - v[0]) if len(v) > 1 else 0.1


def _grid(rows, rs, als):
    """sweep.csv's rows -> [len(rs), len(als)] Final x100, NaN where a point has no row."""
    Z = np.full((len(rs), len(als)), np.nan)
    for row in rows:
        Z[rs.index(row["r_human"]), als.index(row["alpha"])] = 100 * row["Final"]
    return Z


def _extent(rs, als):
    """imshow's extent: each grid value at the centre of its cell."""
    return [als[0] - 0.5 * _step(als), als[-1] + 0.5 * _step(als), rs[0] - 0.5 * _step(rs), rs[-1] + 0.5 * _step(rs)]


def _save(fig, path):
    from experiments.files import write_figure

    write_figure(fig, path)


def run(args) -> int:
    from envs.rollout import run_episodes
    from experiments.files import OutLock, write_json, write_npz
    from experiments.flags import build_env, check_common, pool_of, pool_suffix
    from experiments.methods import method_registry
    from experiments.points import drop_inert_hyper, episode_keys
    from experiments.hosts import agree, is_main
    from experiments.stats import paired
    from experiments.ablation import FULL_METHODS
    from sncore.config import PolicyConfig, parse_set, parse_set_values

    rs = parse_range(args.r_human, "--r-human", 0.0, 0.5)
    als = parse_range(args.alpha, "--alpha", 0.0, 1.0)
    check_common(args, [])
    if args.method not in FULL_METHODS:
        raise ValueError(f"--method must be one of {list(FULL_METHODS)}; got {args.method!r}")
    base = parse_set(args.set)
    sets = parse_set_values(args.set)
    if any(k in ("r_human", "alpha") for k in (s.split("=", 1)[0].strip() for s in args.set)):
        raise ValueError("--set must not name r_human or alpha: they are the sweep's axes")
    base.validate(PolicyConfig())
    env = build_env(args)
    out = pathlib.Path(args.out)
    (out / "points").mkdir(parents=True, exist_ok=True)
    OutLock.take(out)
    seeds = [args.seed + k for k in range(args.seeds)]
    from experiments.methods import method_hyper

    config = {"preset": args.preset, "scenario": args.scenario, "map": args.map, "episodes": args.episodes,
              "seeds": seeds, "humans": args.humans, "humans_react": bool(args.humans_react),
              "humans_in_view": bool(args.humans_in_view),
              "hyperparameters": {k: (v.item() if hasattr(v, "item") else v)
                                  for k, v in dataclasses.asdict(method_hyper(args.method, sets)).items()
                                  if k not in ("r_human", "alpha")}}
    if args.method != "socialnav_map":  # (absent for the default, as in sweeps written before the flag)
        config["method"] = args.method
    if args.env:
        config["env"] = list(args.env)
    if pool_suffix(args):  # (absent for the serial pool, as in sweeps written before the flag)
        config["pool"] = pool_suffix(args)
    cfg_path = out / "sweep.json"
    if cfg_path.exists():
        old = json.loads(cfg_path.read_text())
        for c in (old, config):  # fields added with the safety layer: no effect while it is off
            drop_inert_hyper(c.get("hyperparameters") or {}, keep=("safety",))
        for k in sorted(set(old) | set(config)):
            if old.get(k) != config.get(k):
                raise ValueError(f"{out} holds a sweep with a different {k} ({old.get(k)!r}, now {config.get(k)!r}); "
                                 "use another --out or the same arguments")
    write_json(cfg_path, config)

    points = list(itertools.product(rs, als))
    if PAPER_POINT not in points:
        points.append(PAPER_POINT)  # needed for the paired difference of the best point
    done = _read_rows(out)
    todo = [p for p in points if _key(*p) not in done]
    agree(zlib.crc32(" ".join(_key(*p) for p in todo).encode()), "finished points (points/*.npz)")
    keys = [episode_keys(s, args.episodes) for s in seeds]
    seed_of = np.repeat(seeds, args.episodes)
    factory = method_registry()[args.method]
    grid = set(itertools.product(rs, als))

    def grid_rows():  # the finished points of the grid (the paper's point may lie off it)
        return [_row(float(d["r_human"]), float(d["alpha"]), d, seed_of) for d in done.values()
                if (float(d["r_human"]), float(d["alpha"])) in grid]

    if todo:
        print(f"sweep: {len(points) - len(todo)} of {len(points)} points already in {out}, {len(todo)} to run")
    with Progress(len(todo) * len(seeds) * args.episodes, "sweep") as bar:
        for i, (r, a) in enumerate(todo):
            pol = factory(env, {**sets, "r_human": r, "alpha": a})  # exact: over the method's own values
            per = []
            for j, k in enumerate(keys):
                first = (i * len(seeds) + j) * args.episodes
                o = run_episodes(env, pol, k, slots=args.batch, on_progress=lambda n, f=first: bar.set(f + n),
                                 pool=pool_of(args))
                per.append(o["metrics"])
            per = {m: np.concatenate([p[m] for p in per]) for m in METRICS}
            write_npz(out / "points" / (_key(r, a) + ".npz"), r_human=r, alpha=a, **per)
            done[_key(r, a)] = {"r_human": np.float64(r), "alpha": np.float64(a), **per}
            _write_csv(out / "sweep.csv", grid_rows())
    rows = grid_rows()
    _write_csv(out / "sweep.csv", rows)
    best_row = max(rows, key=lambda r: r["Final"])
    best = (best_row["r_human"], best_row["alpha"])
    ref = done[_key(*PAPER_POINT)]
    bd = done[_key(*best)]
    diff = {k: paired(bd[k], ref[k], seed_of) for k in METRICS}
    write_json(out / "best.json", {"best": {"r_human": best[0], "alpha": best[1]},
                                    "best_metrics": best_row, "paper_point": list(PAPER_POINT),
                                    "paired_difference_from_paper_point": diff})
    if is_main():
        plot(rows, rs, als, out, best)
    print(f"\nbest Final {100 * best_row['Final']:.2f} at r_human {best[0]}, alpha {best[1]}; "
          f"paired difference from the paper's {PAPER_POINT}: {100 * diff['Final']['mean']:+.2f} "
          f"[{100 * diff['Final']['boot95'][0]:+.2f}, {100 * diff['Final']['boot95'][1]:+.2f}] (x100)")
    return 0


def add_parser(sub):
    from experiments.flags import add_common

    p = sub.add_parser("sweep", help="SocialNav-Map over an r_human x alpha grid (resumable)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--r-human", default="0.10:0.50:0.05", help="start:stop:step or comma list (m)")
    p.add_argument("--alpha", default="0.0:1.0:0.1", help="start:stop:step or comma list")
    p.add_argument("--method", default="socialnav_map", help="socialnav_map or socialnav_map/released (its fusion, window, ...)")
    p.add_argument("--out", default="runs/sweep", help="output folder (rerun with the same arguments to resume)")
    add_common(p)
    p.set_defaults(func=run, episodes=128)
