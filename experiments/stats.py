"""Statistics and tables of an evaluation: means over episodes and seeds, bootstrap and paired
intervals, Markdown and LaTeX tables in the paper's column order. Fractions in [0, 1] inside;
tables print x100."""

from __future__ import annotations

import math

import numpy as np

METRICS = ["SR", "SPL", "PSC", "H_Coll", "Final"]
# per-episode quantities reported beside the metrics (metres, steps, metres, wall contacts)
EXTRA = ["path_m", "steps", "min_human_m", "wall_bumps"]
LABELS = {"SR": "SR", "SPL": "SPL", "PSC": "PSC", "H_Coll": "H-Coll", "Final": "Final", "Timeout": "Time-out",
          "Stuck": "Stuck", "Stopped_short": "Stopped short"}
# the outcomes beside SR (success) and H-Coll (collision) in every table: the other three endings
OUTCOME_COLUMNS = ["Timeout", "Stuck", "Stopped_short"]
BOOTSTRAP = 1000  # resamples; fixed generator, so reruns give the same intervals


def bootstrap_means(x, seed_of, n: int = BOOTSTRAP):
    """Bootstrap means of x [E] resampling episodes within each seed's set: [n]."""
    rng = np.random.default_rng(12345)
    means = np.zeros(n)
    groups = [np.nonzero(seed_of == s)[0] for s in np.unique(seed_of)]
    for g in groups:
        idx = rng.integers(0, len(g), size=(n, len(g)))
        means += x[g][idx].sum(axis=1)
    return means / len(x)


def summarise(x, seed_of) -> dict:
    """Mean, std over episodes, 95% normal interval, per-seed means with their std (the paper's
    "mean +- std over seeds") and a 95% bootstrap interval over episodes."""
    x = np.asarray(x, np.float64)
    seed_of = np.asarray(seed_of)
    n = len(x)
    mean = float(x.mean())
    std = float(x.std(ddof=1)) if n > 1 else 0.0
    half = 1.96 * std / math.sqrt(max(n, 1))
    seeds = np.unique(seed_of)
    sm = [float(x[seed_of == s].mean()) for s in seeds]
    boot = bootstrap_means(x, seed_of)
    return {"mean": mean, "std": std, "ci95": [mean - half, mean + half], "seed_means": sm,
            "seed_std": float(np.std(sm, ddof=1)) if len(sm) > 1 else 0.0,
            "boot95": [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))]}


def paired(a, b, seed_of) -> dict:
    """Paired difference a - b over the same episodes: mean, 95% normal and bootstrap intervals,
    and the two-sided p-value of the paired test (normal approximation to the t test)."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    n = len(d)
    mean = float(d.mean())
    se = float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else 0.0
    if se == 0.0:
        p = 1.0 if mean == 0.0 else 0.0
    else:
        p = float(math.erfc(abs(mean / se) / math.sqrt(2.0)))
    boot = bootstrap_means(d, np.asarray(seed_of))
    return {"mean": mean, "ci95": [mean - 1.96 * se, mean + 1.96 * se],
            "boot95": [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))], "p": p}


def _cell(s, k, seeds: int) -> str:
    v = s[k]
    if seeds > 1:
        return f"{100 * v['mean']:.2f} ± {100 * v['seed_std']:.2f}"
    return f"{100 * v['mean']:.2f}"


def _columns(summary):
    """The paper's five metrics, then the other outcomes where every method has them."""
    return METRICS + [k for k in OUTCOME_COLUMNS if all(k in s for s in summary.values())]


def markdown_table(summary, seeds: int = 1) -> str:
    """Methods x (SR, SPL, PSC, H-Coll, Final, and the time-outs, stuck and stopped-short
    endings), x100; "mean ± std over seeds" with several seeds."""
    cols = _columns(summary)
    head = "| method | " + " | ".join(LABELS[k] for k in cols) + " |\n|---|" + "---|" * len(cols)
    rows = [f"| {m} | " + " | ".join(_cell(s, k, seeds) for k in cols) + " |" for m, s in summary.items()]
    return "\n".join([head] + rows)


def transitions(a, b, n: int) -> list:
    """[n, n] counts of (code of a, code of b) over paired episodes (codes 0..n-1)."""
    a, b = np.asarray(a).astype(int), np.asarray(b).astype(int)
    out = np.zeros((n, n), np.int64)
    np.add.at(out, (a, b), 1)
    return out.tolist()


def transition_table(counts, names, row_name: str, col_name: str) -> str:
    """A transition table (``transitions``) as Markdown: rows ``row_name``'s codes, columns
    ``col_name``'s, with the totals."""
    counts = np.asarray(counts)
    head = (f"| {row_name} (rows) / {col_name} (columns) | " + " | ".join(names) + " | total |\n|---|"
            + "---|" * (len(names) + 1))
    rows = [f"| {names[i]} | " + " | ".join(str(int(v)) for v in counts[i]) + f" | {int(counts[i].sum())} |"
            for i in range(len(names))]
    rows.append("| total | " + " | ".join(str(int(v)) for v in counts.sum(0)) + f" | {int(counts.sum())} |")
    return "\n".join([head] + rows)


def intervals_table(summary) -> str:
    """95% bootstrap intervals over episodes, x100."""
    head = ("95% bootstrap intervals over episodes (x100):\n\n| method | " + " | ".join(LABELS[k] for k in METRICS)
            + " |\n|---|" + "---|" * len(METRICS))
    rows = [f"| {m} | " + " | ".join(f"[{100 * s[k]['boot95'][0]:.1f}, {100 * s[k]['boot95'][1]:.1f}]"
                                      for k in METRICS) + " |" for m, s in summary.items()]
    return "\n".join([head] + rows)


def paired_table(summary, ref: str) -> str:
    head = (f"Paired difference from {ref} (same episodes, x100, [95% bootstrap interval], p):\n\n| method | "
            + " | ".join(LABELS[k] for k in METRICS) + " |\n|---|" + "---|" * len(METRICS))
    rows = []
    for m, s in summary.items():
        if "paired_vs" not in s:
            continue
        d = s["paired_vs"][ref]
        rows.append(f"| {m} | " + " | ".join(
            f"{100 * d[k]['mean']:+.2f} [{100 * d[k]['boot95'][0]:+.2f}, {100 * d[k]['boot95'][1]:+.2f}] p={d[k]['p']:.2g}"
            for k in METRICS) + " |")
    return "\n".join([head] + rows)


def _tex_escape(s: str) -> str:
    return s.replace("\\", r"\textbackslash{}").replace("_", r"\_").replace("&", r"\&").replace("%", r"\%")


def latex_table(summary, seeds: int = 1, caption: str = "") -> str:
    """A booktabs table, the paper's column order, then the other outcomes, x100 (mean $\\pm$ std
    over seeds when several)."""
    keys = _columns(summary)
    up = {"SR", "SPL", "PSC", "Final"}
    cols = " & ".join(LABELS[k] + (r" $\uparrow$" if k in up else r" $\downarrow$") for k in keys)
    lines = [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{l" + "c" * len(keys) + "}", r"\toprule",
             f"Method & {cols} \\\\", r"\midrule"]
    for m, s in summary.items():
        cells = []
        for k in keys:
            v = s[k]
            cells.append(f"{100 * v['mean']:.2f} $\\pm$ {100 * v['seed_std']:.2f}" if seeds > 1
                         else f"{100 * v['mean']:.2f}")
        lines.append(f"{_tex_escape(m)} & " + " & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    if caption:
        lines.append(r"\caption{" + _tex_escape(caption) + "}")
    lines.append(r"\end{table}")
    return "\n".join(lines) + "\n"
