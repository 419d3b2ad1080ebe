"""``snmap sweep``: SocialNav-Map over an r_human x alpha grid, every point on the same episodes.

A sweep is one run of the run layer (``experiments.run``): each grid point is the method with
the point's ``r_human`` and ``alpha`` (and the ``--set`` values), labelled ``r<r>_a<alpha>``. Each
finished (point, seed) is written to ``DIR/points/`` as it lands and ``DIR/sweep.csv`` is
rewritten (atomically) as each point completes, so a killed sweep rerun with the same arguments
skips the finished points; the folder also holds what ``snmap evaluate`` writes (``run.json``,
``results.json``, ``episodes.csv``, ...). Hyperparameters are traced: the grid compiles once.
At the end: the Final Score as a heatmap and a 3-D surface (``final_heatmap.png``,
``final_surface.png``, best point marked, like the paper's Figure 4) and the best point's
paired difference from the paper's choice (r_human 0.25 m, alpha 0.5) in ``best.json``.
"""

from __future__ import annotations

import argparse
import itertools
import pathlib
import re
import sys
import zipfile

import numpy as np

from experiments.files import write_figure, write_json, write_text
from experiments.flags import add_common, env_spec, set_values
from experiments.hosts import is_main
from experiments.results import load_results
from experiments.run import MethodSpec, Run, evaluate_run, finished
from experiments.stats import METRICS, paired, summarise
from sncore.variants import ABLATED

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
    cols = ["r_human", "alpha"] + [f"{k}{s}" for k in METRICS for s in ("", "_lo", "_hi")]
    lines = [",".join(cols)]
    for r in sorted(rows, key=lambda r: (r["r_human"], r["alpha"])):
        lines.append(",".join(f"{r[c]:.6g}" for c in cols))
    write_text(path, "\n".join(lines) + "\n")


def _read_legacy(out: pathlib.Path):
    """The points of a sweep folder written before sweeps ran through the run layer
    (``points/r<r>_a<a>.npz``, every seed's episodes in one file): {key: arrays}. A file that does
    not load is named on stderr and left out."""
    rows = {}
    for f in sorted((out / "points").glob("r*_a*.npz")):
        if f.name.endswith(".tmp.npz"):
            continue
        try:
            with np.load(f) as z:
                d = {k: z[k] for k in z.files}
            if not {"r_human", "alpha", *METRICS} <= set(d):
                raise ValueError("missing arrays")
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            print(f"sweep: {f} does not load ({e.__class__.__name__}: {e}); left out", file=sys.stderr)
            continue
        rows[f.stem] = d
    return rows


def read_points(out) -> dict:
    """A sweep folder's finished points as {(r_human, alpha): {metric: [E] per-episode values}}
    (every point on the same episodes, in the same order): from its episodes.csv, or from the
    point files of a folder written before sweeps wrote one."""
    out = pathlib.Path(out)
    if (out / "episodes.csv").exists():
        rows, _ = load_results(out)
        pts = {}
        for label, eps in rows.items():
            m = re.fullmatch(r"r([0-9.]+)_a([0-9.]+)", label)
            if m:
                keys = sorted(eps)
                pts[(float(m.group(1)), float(m.group(2)))] = {k: np.array([eps[e][k] for e in keys]) for k in METRICS}
        return pts
    return {(float(d["r_human"]), float(d["alpha"])): {k: np.asarray(d[k]) for k in METRICS}
            for d in _read_legacy(out).values()}


def alpha_effect(points, lo: float = 0.0, hi: float = 1.0, metric: str = "Final", seed_of=None) -> list:
    """Does alpha matter? Per r_human of a grid (``read_points``' dict; rows missing either end
    are left out): the paired difference ``metric`` at alpha ``hi`` minus at ``lo`` on the same
    episodes (``stats.paired``: mean, 95% normal interval, p), the spread of the row's point means
    (max - min over its alphas) and the number of episodes whose value differs anywhere along the
    row (0: the row is one run). Values as stored (Final a fraction). ``seed_of``: [E] seed of
    each episode (default: one seed)."""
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
    write_figure(fig, path)


def run(args) -> int:
    rs = parse_range(args.r_human, "--r-human", 0.0, 0.5)
    als = parse_range(args.alpha, "--alpha", 0.0, 1.0)
    if args.method not in ABLATED:
        raise ValueError(f"--method must be one of {list(ABLATED)}; got {args.method!r}")
    sets = set_values(args.set)
    if {"r_human", "alpha"} & set(sets):
        raise ValueError("--set must not name r_human or alpha: they are the sweep's axes")
    points = list(itertools.product(rs, als))
    if PAPER_POINT not in points:
        points.append(PAPER_POINT)  # needed for the paired difference of the best point
    specs = [MethodSpec(args.method, {**sets, "r_human": r, "alpha": a}, label=_key(r, a)) for r, a in points]
    r = Run(env=env_spec(args), methods=specs, episodes=args.episodes,
            seeds=tuple(args.seed + k for k in range(args.seeds)), batch=args.batch, pool=args.pool, out=args.out,
            command="sweep")
    out = pathlib.Path(args.out)
    seeds = list(r.seeds)
    seed_of = np.repeat(seeds, args.episodes)
    grid = {_key(*p): p for p in itertools.product(rs, als)}
    before = finished(r)
    done = sum(set(before.get(s.label, {})) == set(seeds) for s in specs)
    print(f"sweep: {done} of {len(points)} points already in {out}, {len(points) - done} to run")
    landed: dict = {}
    rows = {}

    def on_point(label, seed, res):  # each point's row as soon as all its seeds are in
        landed.setdefault(label, {})[seed] = res["metrics"]
        if label in grid and set(landed[label]) == set(seeds):
            per = {k: np.concatenate([landed[label][s][k] for s in seeds]) for k in METRICS}
            rows[label] = _row(*grid[label], per, seed_of)
            if is_main():
                _write_csv(out / "sweep.csv", rows.values())

    res = evaluate_run(r, progress="total", on_point=on_point, verbose=False)
    rows = [rows[k] for k in grid]
    _write_csv(out / "sweep.csv", rows)
    best_row = max(rows, key=lambda row: row["Final"])
    best = (best_row["r_human"], best_row["alpha"])
    diff = {k: paired(res.per[_key(*best)][k], res.per[_key(*PAPER_POINT)][k], seed_of) for k in METRICS}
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
    p = sub.add_parser("sweep", help="SocialNav-Map over an r_human x alpha grid (resumable)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--r-human", default="0.10:0.50:0.05", help="start:stop:step or comma list (m)")
    p.add_argument("--alpha", default="0.0:1.0:0.1", help="start:stop:step or comma list")
    p.add_argument("--method", default="socialnav_map", help="socialnav_map or socialnav_map/released (its fusion, window, ...)")
    p.add_argument("--out", default="runs/sweep", help="output folder (rerun with the same arguments to resume)")
    add_common(p)
    p.set_defaults(func=run, episodes=128)
