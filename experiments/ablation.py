"""``snmap ablation``: the full method and the five Table II variants on the same episodes.

``--method`` names one or more full methods (``socialnav_map``, ``socialnav_map/released``, or
``socialnav_map_plus``, whose variants switch off its additions one at a time); each variant is
paired with its own full method on the same episodes. Writes what ``snmap evaluate``
writes, then replaces ``table.md`` / ``table.tex`` with Table II in the paper's layout (ours beside
the paper's values, each variant's paired Final difference, its verdict: ``experiments.table2``),
adds the report to ``results.json`` (key ``table2``) and draws ``table2.png`` (the paired
differences against the paper's) and ``ablation.png`` (each row's Final with its interval).
"""

from __future__ import annotations

import argparse
import pathlib

from experiments import table2
from experiments.files import write_figure, write_json, write_text
from experiments.flags import add_common, run_of
from experiments.hosts import is_main
from experiments.mechanism import measure
from experiments.run import evaluate_run
from experiments.table2 import PAPER, ROWS
from sncore.variants import ABLATED, ablation_of

FULL = "socialnav_map"
VARIANTS = [f"{FULL}/{r}" for r in ROWS]
# the paper's Table II (Final x100), by row
PAPER_ROW_FINAL = {row: v[-1] for row, v in PAPER.items()}
PAPER_FINAL = {(f"{FULL}/{r}" if r else FULL): v for r, v in PAPER_ROW_FINAL.items()}


def paper_final(method: str):
    """The paper's Final (x100) for the Table II row a method name stands for."""
    for full in ABLATED:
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
    write_figure(fig, path)
    plt.close(fig)


def run(args) -> int:
    fulls = [m for m in args.method.split(",") if m]
    if not fulls or len(set(fulls)) != len(fulls):
        raise ValueError(f"--method must list full methods from {list(ABLATED)}; got {args.method!r}")
    methods = [m for full in fulls for m in ablation_of(full)]
    r = run_of(args, methods, "ablation", paired_with=fulls[0])
    res = evaluate_run(r)
    doc = res.doc
    mech = {}
    if args.mechanism:
        env = r.env.build()
        for full in fulls:
            spec = next(s for s in r.methods if s.name == full)
            mech[full] = measure(env, full, ablation_of(full)[1:], args.mechanism, r.seeds[0], r.batch,
                                 spec.settings_dict, pathlib.Path(r.out) / "points")
    if is_main():
        out = pathlib.Path(r.out)
        rep = table2.report((out / "episodes.csv").read_text(), fulls, mech)  # Table II's full methods only
        if rep:
            doc["table2"] = rep
        if mech and not rep:  # (Table II carries it in its rows)
            doc["mechanism"] = mech
        write_json(out / "results.json", doc)
        if rep:  # (SocialNav-Map+ alone: evaluate's tables, paired with it, are the report)
            write_text(out / "table.md", table2.markdown(rep))
            write_text(out / "table.tex", table2.latex(rep))
            table2.figure(rep, out / "table2.png")
        bar_chart({**doc, "methods": {m: doc["methods"][m] for m in ablation_of(fulls[0])}}, out / "ablation.png")
        if rep:
            print("\n" + table2.markdown(rep))
    return 0


def add_parser(sub):
    p = sub.add_parser("ablation", help="the full method and the Table II variants on the same episodes",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--method", default=FULL, help="comma-separated full methods whose variants run (Table II's, or SocialNav-Map+'s switches): "
                   f"{', '.join(ABLATED)}")
    p.add_argument("--out", default="runs/ablation", help="output folder")
    p.add_argument("--mechanism", type=int, default=0, metavar="N",
                   help="also measure, on the full method's first N episodes of --seed, the share of steps at "
                        "which each variant would act otherwise (0: not measured)")
    add_common(p)
    p.set_defaults(func=run)
