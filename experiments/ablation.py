"""``snmap ablation``: the full method and the five Table II variants on the same episodes.

Writes what ``snmap evaluate`` writes (results.json, table.md, table.tex, results.md,
episodes.csv; each variant's paired difference from the full method) plus ``ablation.png``:
the Final Score of each variant with its 95% bootstrap interval, next to the paper's.
"""

from __future__ import annotations

import argparse
import pathlib

FULL = "socialnav_map"
FULL_METHODS = ("socialnav_map", "socialnav_map/released")  # the methods whose Table II variants exist
ROWS = ["no_intermediate_goal", "no_history", "no_orientation", "no_fusion", "no_dynamic_obstacles"]
VARIANTS = [f"{FULL}/{r}" for r in ROWS]
# the paper's Table II (Final x100), by row
PAPER_ROW_FINAL = {"": 61.21, "no_intermediate_goal": 59.15, "no_history": 59.82, "no_orientation": 55.94,
                   "no_fusion": 57.73, "no_dynamic_obstacles": 56.16}
PAPER_FINAL = {(f"{FULL}/{r}" if r else FULL): v for r, v in PAPER_ROW_FINAL.items()}


def methods_of(full: str):
    """A full method and its five Table II variants."""
    return [full] + [f"{full}/{r}" for r in ROWS]


def paper_final(method: str):
    """The paper's Final (x100) for the Table II row a method name stands for."""
    for full in FULL_METHODS:
        if method == full:
            return PAPER_ROW_FINAL[""]
        if method.startswith(full + "/") and method[len(full) + 1:] in ROWS:
            return PAPER_ROW_FINAL[method[len(full) + 1:]]
    return None


def bar_chart(doc, path, metric: str = "Final"):
    """Bars of ``metric`` (x100) per method with 95% bootstrap intervals, the paper's as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(doc["methods"])
    vals = [100 * doc["methods"][m][metric]["mean"] for m in methods]
    lo = [100 * doc["methods"][m][metric]["boot95"][0] for m in methods]
    hi = [100 * doc["methods"][m][metric]["boot95"][1] for m in methods]
    full = methods[0]
    names = [m.replace(full + "/no_", "w/o ").replace(full, "full").replace("_", " ") for m in methods]
    fig, ax = plt.subplots(figsize=(7.5, 3.6), dpi=120)
    x = range(len(methods))
    ax.bar(x, vals, color=["#3465a4"] + ["#9db4d6"] * (len(methods) - 1),
           yerr=[[v - a for v, a in zip(vals, lo)], [b - v for v, b in zip(vals, hi)]], capsize=4,
           label=f"snmap ({doc['episodes']} episodes x {len(doc['seeds'])} seed(s), preset {doc['preset']})")
    paper = [paper_final(m) for m in methods]
    if metric == "Final" and all(p is not None for p in paper):
        ax.plot(list(x), paper, "o", color="#cc0000", label="paper (Social-HM3D)")
    ax.set_xticks(list(x))
    ax.set_xticklabels(names, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(f"{metric} (x100)")
    ax.set_ylim(min(lo + [p or 100 for p in paper]) - 5, max(hi + [p or 0 for p in paper]) + 5)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("Ablation (Table II), 95% bootstrap intervals", fontsize=9)
    fig.tight_layout()
    path = pathlib.Path(path)
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)


def run(args) -> int:
    from experiments.evaluate import check_common, run_evaluation
    from experiments.hosts import is_main

    if args.method not in FULL_METHODS:
        raise ValueError(f"--method must be one of {list(FULL_METHODS)}; got {args.method!r}")
    methods = methods_of(args.method)
    args.paired_with = args.method
    check_common(args, methods)
    doc = run_evaluation(args, methods, label="ablation")
    if is_main():
        bar_chart(doc, pathlib.Path(args.out) / "ablation.png")
    return 0


def add_parser(sub):
    from experiments.evaluate import add_common

    p = sub.add_parser("ablation", help="the full method and the Table II variants on the same episodes",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--method", default=FULL, help=f"full method whose Table II variants run: {', '.join(FULL_METHODS)}")
    p.add_argument("--out", default="runs/ablation", help="output folder")
    add_common(p)
    p.set_defaults(func=run)
