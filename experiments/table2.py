"""Table II as the paper lays it out, from an ablation run's per-episode results.

``report(episodes_csv_text)`` pairs every variant with its own full method on the same (seed,
episode) rows, and gives each row a verdict against the paper's difference: *reproduces* (same
sign, 95% interval excluding 0), *contradicts* (opposite sign, interval excluding 0) or
*unresolved*. ``markdown``, ``latex`` and ``figure`` draw it. Everything recomputes from the CSV,
so the published numbers can be checked against the episodes they come from.
"""

from __future__ import annotations

import csv

import numpy as np

from experiments import stats

__all__ = ["PAPER", "ROWS", "draw", "figure", "latex", "markdown", "report", "verdict"]

ROWS = ["no_intermediate_goal", "no_history", "no_orientation", "no_fusion", "no_dynamic_obstacles"]
LABELS = {"": "SocialNav-Map (Full)", "no_intermediate_goal": "w/o Intermediate Goal",
          "no_history": "w/o History Prediction", "no_orientation": "w/o Orientation Prediction",
          "no_fusion": "w/o Trajectory Fusion", "no_dynamic_obstacles": "w/o Dynamic Obstacles"}
METRICS = stats.METRICS  # SR, SPL, PSC, H_Coll, Final
# the paper's Table II (Social-HM3D, x100): SR, SPL, PSC, H-Coll, Final. (Its text gives 58.94 for
# w/o orientation, its table 55.94; the table is quoted.)
PAPER = {"": (51.71, 43.91, 89.12, 30.36, 61.21),
         "no_intermediate_goal": (49.24, 41.18, 88.95, 32.47, 59.15),
         "no_history": (50.13, 42.26, 88.74, 31.89, 59.82),
         "no_orientation": (45.87, 41.95, 88.46, 38.12, 55.94),
         "no_fusion": (48.69, 40.81, 88.32, 34.58, 57.73),
         "no_dynamic_obstacles": (47.35, 39.67, 87.29, 36.94, 56.16)}


def paper_diff(row: str, metric: str = "Final") -> float:
    """The paper's variant - full difference (x100)."""
    i = METRICS.index(metric)
    return PAPER[row][i] - PAPER[""][i]


def verdict(ours: dict, paper: float) -> str:
    """``ours``: a paired difference (``stats.paired``, fractions); ``paper``: x100."""
    lo, hi = ours["ci95"]
    if lo <= 0 <= hi or paper == 0:
        return "unresolved"
    return "reproduces" if (ours["mean"] > 0) == (paper > 0) else "contradicts"


def _read(text: str):
    """{method: {(seed, episode): {metric: value}}} from an episodes.csv."""
    per = {}
    for r in csv.DictReader(text.splitlines()):
        per.setdefault(r["method"], {})[(int(r["seed"]), int(r["episode"]))] = {k: float(r[k]) for k in METRICS}
    return per


def report(episodes_csv: str, fulls, mechanism=None) -> dict:
    """{full: {"episodes", "seeds", "rows": {row: {"summary": {metric: summarise}, "paired":
    {metric: paired vs full} (variants only), "paper": {metric: x100}, "paper_diff_final",
    "verdict", "acts_differently" (where ``mechanism`` {full: {variant: measure}} has it)}}}} for
    each full method of ``fulls`` whose six rows are all in the CSV, over the (seed, episode) keys
    all six hold."""
    per = _read(episodes_csv)
    out = {}
    for full in fulls:
        names = {row: (f"{full}/{row}" if row else full) for row in ["", *ROWS]}
        if not all(n in per for n in names.values()):
            continue
        keys = sorted(set.intersection(*(set(per[n]) for n in names.values())))
        seed_of = np.array([k[0] for k in keys])
        vals = {row: {m: np.array([per[n][k][m] for k in keys]) for m in METRICS} for row, n in names.items()}
        rows = {}
        for row in names:
            r = {"method": names[row], "summary": {m: stats.summarise(vals[row][m], seed_of) for m in METRICS},
                 "paper": dict(zip(METRICS, PAPER[row]))}
            if row:
                r["paired"] = {m: stats.paired(vals[row][m], vals[""][m], seed_of) for m in METRICS}
                r["paper_diff_final"] = paper_diff(row)
                r["verdict"] = verdict(r["paired"]["Final"], r["paper_diff_final"])
                m = (mechanism or {}).get(full, {}).get(names[row])
                if m is not None:
                    r["acts_differently"] = m
            rows[row or "full"] = r
        out[full] = {"episodes": len(keys), "seeds": sorted({int(s) for s in seed_of}), "rows": rows}
    return out


def _cell(d) -> str:
    return f"{100 * d['mean']:+.2f} [{100 * d['ci95'][0]:+.2f}, {100 * d['ci95'][1]:+.2f}]"


def markdown(rep: dict) -> str:
    """One table per full method: ours and the paper's five metrics, the paired Final difference
    with its interval, the paper's difference and the verdict."""
    out = []
    for full, r in rep.items():
        out.append(f"`{full}`: {r['episodes']} paired episodes (seeds {', '.join(map(str, r['seeds']))}), x100; "
                   "each variant paired with the full method on the same episodes (95% normal interval).\n")
        out.append("| row | SR | SPL | PSC | H-Coll | Final | paper SR | paper SPL | paper PSC | paper H-Coll | "
                   "paper Final | paired Final | paper's difference | verdict |")
        out.append("|---" * 14 + "|")
        for row in ["full", *ROWS]:
            x = r["rows"][row]
            ours = " | ".join(f"{100 * x['summary'][m]['mean']:.2f}" for m in METRICS)
            paper = " | ".join(f"{x['paper'][m]:.2f}" for m in METRICS)
            tail = (f"{_cell(x['paired']['Final'])} | {x['paper_diff_final']:+.2f} | {x['verdict']}" if row != "full"
                    else " | | ")
            out.append(f"| {LABELS['' if row == 'full' else row]} | {ours} | {paper} | {tail} |")
        out.append("")
        notes = [f"- {LABELS[row]} ({r['rows'][row]['verdict']}): {CHANGES[row]}; "
                 + _acts(r["rows"][row]["acts_differently"]) for row in ROWS
                 if r["rows"][row]["verdict"] != "reproduces" and "acts_differently" in r["rows"][row]]
        if notes:
            out += ["What each row that does not reproduce changes in the robot's behaviour:", "", *notes, ""]
    return "\n".join(out)


# what each variant switches off, in the robot's terms
CHANGES = {"no_intermediate_goal": "a goal outside the planning window is aimed at where the line to it leaves the "
                                   "window, not at a point a third of the window away",
           "no_history": "humans are predicted along their heading only (no line fitted to their recent track)",
           "no_orientation": "humans are predicted from their recent track only (not at all while it is too "
                             "short)",
           "no_fusion": "both predicted trajectories are stamped as they are instead of one weighted blend",
           "no_dynamic_obstacles": "humans and their predictions are not obstacles: the planner sees the static map "
                                   "only"}


def _pct(x) -> str:
    return f"{round(100 * x, 1) + 0.0:.1f}"  # + 0.0: an interval's -1e-17 edge prints 0.0, not -0.0


def _acts(m) -> str:
    return (f"on the full method's own episodes it would act otherwise at {_pct(m['pooled'])}% of the steps "
            f"(per-episode mean {_pct(m['mean'])}% [{_pct(m['ci95'][0])}, {_pct(m['ci95'][1])}], "
            f"{m['episodes']} episodes)")


def latex(rep: dict) -> str:
    """The paper's Table II layout (booktabs), ours beside the paper's Final, one block per full method."""
    lines = [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{lcccccccl}", r"\toprule",
             r"Methods & SR $\uparrow$ & SPL $\uparrow$ & PSC $\uparrow$ & H-Coll $\downarrow$ & Final $\uparrow$ "
             r"& Final (paper) & $\Delta$Final [95\%] & verdict \\"]
    for full, r in rep.items():
        lines.append(r"\midrule")
        lines.append(r"\multicolumn{9}{l}{\texttt{" + full.replace("_", r"\_") + "}, " + str(r["episodes"])
                     + r" paired episodes} \\")
        for row in ["full", *ROWS]:
            x = r["rows"][row]
            cells = " & ".join(f"{100 * x['summary'][m]['mean']:.2f}" for m in METRICS)
            if row == "full":
                tail = f"{x['paper']['Final']:.2f} & & "
            else:
                d = x["paired"]["Final"]
                tail = (f"{x['paper']['Final']:.2f} & {100 * d['mean']:+.2f} [{100 * d['ci95'][0]:+.2f}, "
                        f"{100 * d['ci95'][1]:+.2f}] & {x['verdict']}")
            lines.append(f"{LABELS['' if row == 'full' else row]} & {cells} & {tail} \\\\")
    lines += [r"\bottomrule", r"\end{tabular}",
              r"\caption{Table II: each variant's Final paired with its full method on the same episodes "
              r"(x100); the paper's values from Social-HM3D.}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def figure(rep: dict, path) -> None:
    """``draw(rep)`` written to ``path`` (PNG)."""
    import matplotlib.pyplot as plt

    from experiments.files import write_figure

    fig = draw(rep)
    write_figure(fig, path)
    plt.close(fig)


def draw(rep: dict):
    """Each variant's paired Final difference with its 95% interval, one colour per full method,
    the paper's differences as red markers; returns the matplotlib figure."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 3.6), dpi=120)
    n = max(len(rep), 1)
    for j, (full, r) in enumerate(rep.items()):
        xs = [i + (j - (n - 1) / 2) * 0.25 for i in range(len(ROWS))]
        d = [r["rows"][row]["paired"]["Final"] for row in ROWS]
        mean = [100 * x["mean"] for x in d]
        err = [[100 * (x["mean"] - x["ci95"][0]) for x in d], [100 * (x["ci95"][1] - x["mean"]) for x in d]]
        ax.errorbar(xs, mean, yerr=err, fmt="o", capsize=4, label=f"{full} ({r['episodes']} episodes)")
    ax.plot(range(len(ROWS)), [paper_diff(row) for row in ROWS], "D", color="#cc0000", label="paper (Social-HM3D)")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xticks(range(len(ROWS)))
    ax.set_xticklabels([LABELS[r].replace(" Prediction", "") for r in ROWS], rotation=15, ha="right", fontsize=8)
    ax.set_ylabel("Final: variant - full (x100)")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("Table II: paired differences, 95% intervals", fontsize=9)
    fig.tight_layout()
    return fig
