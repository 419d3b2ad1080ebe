"""``snmap ablation``: the full method and the five Table II variants on the same episodes.

Writes what ``snmap evaluate`` writes (results.json, table.md, table.tex, results.md,
episodes.csv; each variant's paired difference from the full method) plus ``ablation.png``:
the Final Score of each variant with its 95% bootstrap interval, next to the paper's.
"""

from __future__ import annotations

import argparse
import pathlib

FULL = "socialnav_map"
VARIANTS = ["socialnav_map/no_intermediate_goal", "socialnav_map/no_history", "socialnav_map/no_orientation",
            "socialnav_map/no_fusion", "socialnav_map/no_dynamic_obstacles"]
PAPER_FINAL = {FULL: 61.21, "socialnav_map/no_intermediate_goal": 59.15, "socialnav_map/no_history": 59.82,
               "socialnav_map/no_orientation": 55.94, "socialnav_map/no_fusion": 57.73,
               "socialnav_map/no_dynamic_obstacles": 56.16}


def bar_chart(doc, path, metric: str = "Final"):
    """Bars of ``metric`` (x100) per method with 95% bootstrap intervals, the paper's as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(doc["methods"])
    vals = [100 * doc["methods"][m][metric]["mean"] for m in methods]
    lo = [100 * doc["methods"][m][metric]["boot95"][0] for m in methods]
    hi = [100 * doc["methods"][m][metric]["boot95"][1] for m in methods]
    names = [m.replace("socialnav_map/no_", "w/o ").replace("socialnav_map", "full").replace("_", " ") for m in methods]
    fig, ax = plt.subplots(figsize=(7.5, 3.6), dpi=120)
    x = range(len(methods))
    ax.bar(x, vals, color=["#3465a4"] + ["#9db4d6"] * (len(methods) - 1),
           yerr=[[v - a for v, a in zip(vals, lo)], [b - v for v, b in zip(vals, hi)]], capsize=4,
           label=f"snmap ({doc['episodes']} episodes x {len(doc['seeds'])} seed(s), preset {doc['preset']})")
    paper = [PAPER_FINAL.get(m) for m in methods]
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

    methods = [FULL] + VARIANTS
    args.paired_with = FULL
    check_common(args, methods)
    doc = run_evaluation(args, methods, label="ablation")
    if is_main():
        bar_chart(doc, pathlib.Path(args.out) / "ablation.png")
    return 0


def add_parser(sub):
    from experiments.evaluate import add_common

    p = sub.add_parser("ablation", help="the full method and the Table II variants on the same episodes",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default="runs/ablation", help="output folder")
    add_common(p)
    p.set_defaults(func=run)
