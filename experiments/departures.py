"""``snmap departures``: every departure of snmap's SocialNav-Map and benchmark from the released
program, measured one at a time on the same episodes.

Method rows: ``socialnav_map/pre_departures`` (snmap's values on every row before the departures
were measured, pinned) and, for each row, ``socialnav_map/released_<row>`` (that row's released
value, everything else as before), paired on the same episodes; then ``socialnav_map`` (the
defaults chosen from them) and, with ``--whole``, ``socialnav_map/released`` (every row at once).
Benchmark rows: ``astar`` and ``orca_falcon`` on the preset as it is and with one released rule
switched on (``--env``), each in ``OUT/benchmark/<row>``. Writes ``OUT/departures.md``: one line
per row with the paired effect on SR, H-Coll and Final (x100, mean and 95% interval) and the
default chosen. Every run resumes from its finished points.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import pathlib

import numpy as np

from experiments import stats
from experiments.files import write_text
from experiments.flags import add_common, run_of
from experiments.hosts import is_main
from experiments.run import evaluate_run, finished
from experiments.stats import paired
from sncore.variants import DEPARTURES

# row -> (the paper's text, the released code, snmap's default)
METHOD_ROWS = {
    "window": ("20 m x 20 m map at 5 cm", "480 x 480 local map (24 m) re-centred every 10 steps; intermediate goal 8 m away",
               "192-cell window (9.6 m) centred every step; intermediate goal 3.2 m away"),
    "fusion": ("w_hist_k = w_base alpha^k, w_base not given, best alpha 0.5",
               "w_base 0.1, alpha 0.3, only the first 3 points blended", "w_base 1.0, alpha 0.5, all 10 points"),
    "footprint": ("prediction width 0.25 m",
                  "lateral samples -0.15 ... +0.10 m, weighted: disk(3) above 0.5, disk(1) 0.2-0.5",
                  "a 0.25 m disk at every predicted point"),
    "decay": ("T_decay = 5", "predicted disks rebuilt every step (one step); the trail of positions 5 steps",
              "every disk lives 5 steps"),
    "around": ("FMM", "scikit-fmm plus an 'around' cost in the 9 x 9 band next to obstacles", "FMM only"),
    "clearing": ("-", "explored - maxpool3x3(obstacle) > 0.8 in the view cleared", "cells seen as floor only cleared"),
    "marks": ("-", "2 cells long, width 1 growing by 2 per stuck step up to 5", "3 x (3-9) cells"),
}
# row -> (the released benchmark, snmap's default, --env values)
BENCH_ROWS = {
    "repel": ("humans pushed by humans within 2 m in front (8 v exp(-d^2/8)); bodies may overlap",
              "humans blocked (no move within 2 r + 5 cm, none toward anyone 0.8 m ahead)",
              ["humans.avoidance=repel"]),
    "body": ("physics contact with the robot's body, about 1.1 m long", "two disks, 0.25 + 0.3 m",
             ["robot.body_length_m=1.1"]),
    "geodesic": ("PSC and success on geodesic distances", "straight-line distances", ["geodesic_metrics=true"]),
    "astar15": ("A* forward within 15 deg, forced forward after three alternating turns",
                "A* forward within one turn step", ["astar_tolerance_deg=15", "astar_forced_forward=true"]),
    "start": ("about 7% of episodes start with a person inside the robot's footprint (shared notes, peers)",
              "humans start at least 2 m from the robot", ["humans.start_in_footprint=0.07"]),
}
BENCH_ALL = [v for row in BENCH_ROWS.values() for v in row[2]]
BENCH_METHODS = ["astar", "orca_falcon"]
METRICS = ("SR", "H_Coll", "Final")


def _cell(d) -> str:
    return f"{100 * d['mean']:+.2f} [{100 * d['ci95'][0]:+.2f}, {100 * d['ci95'][1]:+.2f}]"


def _abs(s) -> str:
    return f"{100 * s['mean']:.2f}"


REF = "socialnav_map/pre_departures"  # snmap's values on every row before the departures were measured
# row -> the default chosen, and why (the rule: the paper's text where it speaks, the released code
# where it is silent, unless the row's effect is resolved and there is a reason; where both give the
# same results, the cheaper may stay)
CHOICES = {
    "window": "192 cells kept (the paper is silent on the local map; released 480): Final and H-Coll the same "
              "within their intervals and SR's gain at the edge of resolution, while the policy step costs 6.4 times "
              "as much (3.9 against 24.9 ms, bench/window_cost.py)",
    "fusion": "w_base 0.1 and the first 3 points (released: the paper gives neither), alpha 0.5 (the paper's); "
              "no effect either way",
    "footprint": "the 0.25 m disk: the paper's text; the band's effect is unresolved",
    "decay": "every disk 5 steps: the paper's T_decay; the one-step disks' effect is unresolved",
    "around": "on (released; the paper names FMM only): resolved, fewer collisions and a higher SR",
    "clearing": "released (the paper is silent; unresolved, the same cost)",
    "marks": "released (the paper is silent): resolved, a higher SR",
}


WHOLE = "docs/results/departures/whole"  # the released method as a whole, 3 x 1,000 default episodes


def method_table(doc, whole=None) -> str:
    """The departures table: one line per row (its paired effect against ``REF``) with the choice
    made for it, then the chosen defaults and the released method as a whole (``whole``: the
    results.json of ``WHOLE``'s run, when there is one)."""
    m = doc["methods"]
    head = ("| row | paper's text | released code | snmap before | SR | H-Coll | Final | default chosen, and why |\n"
            "|---|---|---|---|---|---|---|---|")
    lines = [head]
    for row, (paper, rel, ours) in METHOD_ROWS.items():
        name = f"socialnav_map/released_{row}"
        if REF not in m.get(name, {}).get("paired_vs", {}):
            continue
        d = m[name]["paired_vs"][REF]
        lines.append(f"| {row} | {paper} | {rel} | {ours} | " + " | ".join(_cell(d[k]) for k in METRICS)
                     + f" | {CHOICES.get(row, '')} |")
    for name, label in (("socialnav_map", "the defaults chosen (`socialnav_map`)"),
                        ("socialnav_map/released", "every row released (`socialnav_map/released`)")):
        if REF in m.get(name, {}).get("paired_vs", {}):
            d = m[name]["paired_vs"][REF]
            lines.append(f"| {label} | | | | " + " | ".join(_cell(d[k]) for k in METRICS) + " | |")
    if REF in m:
        full = m[REF]
        lines.append(f"\nPaired differences (x100, 95% normal interval) from `{REF}` (snmap before the "
                     f"departures were measured) on the same {doc['episodes']} x {len(doc['seeds'])} episodes "
                     f"(SR {_abs(full['SR'])}, H-Coll {_abs(full['H_Coll'])}, Final {_abs(full['Final'])}).")
    if whole is not None and "socialnav_map" in whole["methods"].get("socialnav_map/released", {}).get("paired_vs", {}):
        d = whole["methods"]["socialnav_map/released"]["paired_vs"]["socialnav_map"]
        n = whole["episodes"] * len(whole["seeds"])
        lines.append(f"\nThe released method as a whole against the defaults chosen (`socialnav_map/released` - "
                     f"`socialnav_map`) on {n} episodes of the default preset (the released benchmark's rules; "
                     f"`{WHOLE}`): " + ", ".join(f"{k.replace('_', '-')} {_cell(d[k])}" for k in METRICS) + ".")
    if "socialnav_map" in m.get("socialnav_map/released", {}).get("paired_vs", {}):
        d = m["socialnav_map/released"]["paired_vs"]["socialnav_map"]
        lines.append("\nThe released method against the defaults chosen (`socialnav_map/released` - `socialnav_map`): "
                     + ", ".join(f"{k.replace('_', '-')} {_cell(d[k])}" for k in METRICS) + ".")
    return "\n".join(lines)


def _per_episode(folder: pathlib.Path):
    """{method: {(seed, episode): {metric: value}}} from a run's episodes.csv."""
    per = {}
    for r in csv.DictReader((folder / "episodes.csv").read_text().splitlines()):
        per.setdefault(r["method"], {})[(int(r["seed"]), int(r["episode"]))] = {k: float(r[k]) for k in METRICS}
    return per


def bench_table(out: pathlib.Path) -> str:
    """One line per (benchmark row, method): H-Coll as is and with the rule, and the paired
    difference of H-Coll and Final (x100, 95% interval) over the episodes both runs hold (the same
    keys: the same layouts, starts, goals and routes; the rule changes what happens in them)."""


    base = out / "benchmark" / "default"
    if not (base / "episodes.csv").exists():
        return ""
    b = _per_episode(base)
    head = ("| row | released benchmark | snmap default | method | episodes | H-Coll (default -> rule) | "
            "paired H-Coll | paired Final |\n|---|---|---|---|---|---|---|---|")
    lines = [head]
    for row in [*BENCH_ROWS, "released"]:
        f = out / "benchmark" / row
        if not (f / "episodes.csv").exists():
            continue
        a = _per_episode(f)
        rel, ours = (BENCH_ROWS[row][:2] if row in BENCH_ROWS else ("all of the above", "none of them"))
        for m in BENCH_METHODS:
            if m not in a or m not in b:
                continue
            keys = sorted(set(a[m]) & set(b[m]))
            seed_of = np.array([k[0] for k in keys])
            va = {k: np.array([a[m][e][k] for e in keys]) for k in METRICS}
            vb = {k: np.array([b[m][e][k] for e in keys]) for k in METRICS}
            dh, dfin = paired(va["H_Coll"], vb["H_Coll"], seed_of), paired(va["Final"], vb["Final"], seed_of)
            lines.append(f"| {row} | {rel} | {ours} | {m} | {len(keys)} | {100 * vb['H_Coll'].mean():.2f} -> "
                         f"{100 * va['H_Coll'].mean():.2f} | {_cell(dh)} | {_cell(dfin)} |")
    return "\n".join(lines)


def finished_doc(run):
    """The paired summary of the methods of ``run`` whose points (in ``run.out``) have all their
    seeds finished by today's code, without running anything: for ``--table-only`` while a run
    goes on."""


    done = finished(run)
    seeds = list(run.seeds)
    per = {m: {k: np.concatenate([done[m][s]["metrics"][k] for s in seeds]) for k in stats.METRICS}
           for m in run.labels if set(done.get(m, {})) == set(seeds)}
    seed_of = np.repeat(seeds, run.episodes)
    doc = {"episodes": run.episodes, "seeds": seeds, "methods": {}}
    for m, v in per.items():
        doc["methods"][m] = {k: stats.summarise(v[k], seed_of) for k in stats.METRICS}
        refs = [r for r in (REF, "socialnav_map") if r in per and r != m
                and (r == REF or m == "socialnav_map/released")]
        if refs:
            doc["methods"][m]["paired_vs"] = {r: {k: stats.paired(v[k], per[r][k], seed_of) for k in stats.METRICS}
                                              for r in refs}
    return doc


def run(args) -> int:
    out = pathlib.Path(args.out)
    if args.part in ("method", "all"):
        rows = [r for r in args.rows.split(",") if r] if args.rows else list(DEPARTURES)
        bad = [r for r in rows if r not in DEPARTURES]
        if bad or not rows:
            raise ValueError(f"--rows must list rows from {list(DEPARTURES)}; got {args.rows!r}")
        methods = [REF] + [f"socialnav_map/released_{k}" for k in rows] + ["socialnav_map"]
        if args.whole:
            methods.append("socialnav_map/released")
        every = [REF] + [f"socialnav_map/released_{k}" for k in DEPARTURES] + ["socialnav_map", "socialnav_map/released"]
        if not args.table_only:
            evaluate_run(run_of(args, methods, "departures", paired_with=REF))
            # the folder's results files hold every finished row, not only those of --rows
            # (every point is there, so this only loads)
            done = [m for m in every if m in finished_doc(run_of(args, every, "departures", paired_with=REF))["methods"]]
            if set(done) - set(methods):
                evaluate_run(run_of(args, done, "departures", paired_with=REF))
            methods = list(dict.fromkeys(methods + done))
        doc = finished_doc(run_of(args, methods, "departures", paired_with=REF))  # the same table whether run or read
        wf = out / "whole" / "results.json"
        whole = json.loads(wf.read_text()) if wf.exists() else None
        if REF in doc["methods"] and is_main():
            write_text(out / "departures.md", method_table(doc, whole) + "\n")
            print(method_table(doc, whole))
    if args.part in ("benchmark", "all") and args.table_only:
        write_text(out / "benchmark.md", bench_table(out) + "\n")
        print(bench_table(out))
    elif args.part in ("benchmark", "all"):
        for row, envs in [("default", []), *((r, v[2]) for r, v in BENCH_ROWS.items()), ("released", BENCH_ALL)]:
            a = copy.copy(args)
            a.env = list(args.env) + envs
            evaluate_run(run_of(a, BENCH_METHODS, f"benchmark departure {row}", out=out / "benchmark" / row,
                                paired_with="astar"))
        if is_main():
            write_text(out / "benchmark.md", bench_table(out) + "\n")
    return 0


def add_parser(sub):
    p = sub.add_parser("departures", help="snmap's departures from the released method and benchmark, one at a time",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--part", choices=["method", "benchmark", "all"], default="all", help="which rows to run")
    p.add_argument("--rows", default=None, help="comma-separated method rows to run (default: all): "
                   "window, fusion, footprint, decay, around, clearing, marks")
    p.add_argument("--whole", action="store_true", help="also run socialnav_map/released (every method row at once)")
    p.add_argument("--table-only", action="store_true", help="write the tables from what has finished; run nothing")
    p.add_argument("--out", default="runs/departures", help="output folder (rerun with the same arguments to resume)")
    add_common(p)
    p.set_defaults(func=run, episodes=1000)
