"""``snmap compare``: paired differences between two evaluations of the same episodes.

``snmap evaluate`` pairs methods within one run. Two runs of the same seeds under different
settings (a human model, an observation tier, a preset rule) hold the same episodes too: episode i
of seed s is drawn from ``fold_in(PRNGKey(s), i)`` whatever the humans do afterwards. This command
pairs two results folders row by row on (seed, episode), per method, from their ``episodes.csv``:
OTHER - BASE, with the 95% normal and bootstrap intervals and the paired test's p-value of
``experiments.stats.paired``. An episode redrawn a different number of times in the two runs is not
the same episode and is left out (counted). No simulation: it reads files only.
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

from experiments.files import write_json, write_text
from experiments.results import load_results
from envs.metrics import OUTCOMES
from experiments.stats import LABELS, METRICS, paired, transition_table, transitions

__all__ = ["compare", "config_differences", "draw_differences", "markdown"]

_KEYS = ("method", "seed", "episode", "redraws")


class _Missing:
    def __repr__(self):
        return "(not recorded)"


MISSING = _Missing()
# configuration fields that decide what an episode's key draws (the floor plan, start and goal,
# the humans' count, routes and speeds): when one differs, the two runs pair the same keys but
# not the same episodes
DRAW_FIELDS = ("preset", "scene.", "robot.radius_m", "humans.max_humans", "humans.min_humans",
               "humans.fixed_count", "humans.area_per_human_m2", "humans.radius_m", "humans.waypoints",
               "humans.on_path_prob", "humans.route_res_m", "humans.start_in_footprint", "humans.step_m",
               "humans.speed_lo", "humans.speed_hi", "humans.route")


def config_differences(a: dict, b: dict, prefix: str = "") -> list[tuple[str, object, object]]:
    """The (field, base value, other value) of every configuration field that differs, nested
    fields dotted (``humans.avoidance``); ``MISSING`` where a run's results.json does not record
    the field (written before it existed)."""
    out = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k, MISSING), b.get(k, MISSING)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_differences(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.append((f"{prefix}{k}", va, vb))
    return out


def draw_differences(diffs) -> list[str]:
    """The fields among ``config_differences``, recorded by both runs, that change the episodes
    themselves."""
    return [k for k, va, vb in diffs if va is not MISSING and vb is not MISSING
            and any(k == f or (f.endswith(".") and k.startswith(f)) for f in DRAW_FIELDS)]


def compare(base: dict, other: dict, methods=None) -> dict:
    """Per method in both runs (or ``methods``): the paired difference other - base of every
    metric and per-episode quantity both hold, over the (seed, episode) rows both hold with the
    same redraw count. Returns {method: {"episodes", "left_out", "seeds", "base", "other",
    "paired": {column: stats.paired}}} (means of each side over the paired rows)."""
    shared = [m for m in base if m in other]
    if methods is None:
        methods = shared
        if not methods:
            raise ValueError(f"the two runs share no method (base: {sorted(base)}; other: {sorted(other)})")
    for m in methods:
        for name, run in (("base", base), ("other", other)):
            if m not in run:
                raise ValueError(f"--methods: {m!r} is not in the {name} run (it has {sorted(run)})")
    out = {}
    for m in methods:
        a, b = base[m], other[m]
        keys = sorted(set(a) & set(b))
        same = [k for k in keys if a[k].get("redraws", 0.0) == b[k].get("redraws", 0.0)]
        if not same:
            raise ValueError(f"method {m!r}: the two runs share no episode (seed, episode)")
        cols = [c for c in a[same[0]] if c in b[same[0]] and c not in _KEYS]
        cols = [c for c in METRICS if c in cols] + [c for c in cols if c not in METRICS]
        seed_of = np.array([k[0] for k in same])
        entry = {"episodes": len(same), "left_out": len(keys) - len(same),
                 "seeds": sorted({int(s) for s in seed_of}), "base": {}, "other": {}, "paired": {}}
        for c in cols:
            xa = np.array([a[k][c] for k in same], np.float64)
            xb = np.array([b[k][c] for k in same], np.float64)
            # (a quantity undefined in an episode, min_human_m without humans: that row left out)
            fin = np.isfinite(xa) & np.isfinite(xb)
            if not fin.any():
                continue
            entry["base"][c], entry["other"][c] = float(xa[fin].mean()), float(xb[fin].mean())
            entry["paired"][c] = dict(paired(xb[fin], xa[fin], seed_of[fin]), n=int(fin.sum()))
        if "outcome" in cols:  # how each episode's ending moved from the base run to the other
            entry["outcome_transitions"] = {"rows": "base", "columns": "other", "outcomes": list(OUTCOMES),
                                            "counts": transitions([a[k]["outcome"] for k in same],
                                                                  [b[k]["outcome"] for k in same], len(OUTCOMES))}
        out[m] = entry
    return out


def markdown(result: dict, base_name: str, other_name: str, diffs) -> str:
    """The comparison as Markdown: what differs between the runs, then per method the two sides'
    means and the paired difference (metrics x100)."""
    lines = [f"Paired on the same episodes: {other_name} - {base_name} (x100 for the metrics; [95% bootstrap "
             "interval], p).", ""]
    if diffs:
        lines.append("The runs differ in: " + "; ".join(f"`{k}` {va!r} -> {vb!r}" for k, va, vb in diffs) + ".")
        drawn = draw_differences(diffs)
        if drawn:
            lines += ["", "**Not the same episodes**: the runs differ in " + ", ".join(f"`{k}`" for k in drawn)
                      + ", which decide what an episode's key draws (floor plan, start, goal, the humans and "
                      "their routes), so the rows pair keys, not episodes."]
    else:
        lines.append("The runs' configurations are the same.")
    lines.append("")
    cols = [c for c in METRICS if all(c in r["paired"] for r in result.values())]
    lines.append("| method | episodes | " + " | ".join(f"{LABELS[c]} base / other | {LABELS[c]} paired" for c in cols)
                 + " |")
    lines.append("|---|---|" + "---|---|" * len(cols))
    for m, r in result.items():
        cells = []
        for c in cols:
            d = r["paired"][c]
            cells.append(f"{100 * r['base'][c]:.2f} / {100 * r['other'][c]:.2f}")
            cells.append(f"{100 * d['mean']:+.2f} [{100 * d['boot95'][0]:+.2f}, {100 * d['boot95'][1]:+.2f}] "
                         f"p={d['p']:.2g}")
        lines.append(f"| {m} | {r['episodes']} | " + " | ".join(cells) + " |")
    for m, r in result.items():
        if "outcome_transitions" in r:
            t = r["outcome_transitions"]
            lines += ["", f"{m}: outcomes, paired episode by episode (base in rows, other in columns):", "",
                      transition_table(t["counts"], t["outcomes"], "base", "other")]
    left = {m: r["left_out"] for m, r in result.items() if r["left_out"]}
    if left:
        lines += ["", "Left out (redrawn a different number of times, so not the same episode): "
                  + ", ".join(f"{m} {n}" for m, n in left.items()) + "."]
    return "\n".join(lines) + "\n"


def run(args) -> int:
    base, cfg_a = load_results(args.base)
    other, cfg_b = load_results(args.other)
    methods = [m for m in args.methods.split(",") if m] if args.methods else None
    result = compare(base, other, methods)
    diffs = config_differences(cfg_a, cfg_b)
    text = markdown(result, str(args.base), str(args.other), diffs)
    print(text, end="")
    if args.out:
        out = pathlib.Path(args.out)
        rec = lambda v: None if v is MISSING else v  # noqa: E731
        doc = {"base": str(args.base), "other": str(args.other),
               "differences": [{"field": k, "base": rec(va), "other": rec(vb)} for k, va, vb in diffs],
               "not_the_same_episodes": draw_differences(diffs), "methods": result}
        write_json(out / "compare.json", doc)
        write_text(out / "compare.md", text)
    return 0


def add_parser(sub):
    p = sub.add_parser("compare", help="paired differences between two runs of the same episodes",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("base", help="results folder (with episodes.csv) to compare against")
    p.add_argument("other", help="results folder of the same seeds under other settings")
    p.add_argument("--methods", default=None, help="comma-separated methods (default: every method in both)")
    p.add_argument("--out", default=None, help="also write compare.json and compare.md here")
    p.set_defaults(func=run)
