"""``snmap departures``: every departure of snmap's SocialNav-Map and benchmark from the released
program, measured one at a time on the same episodes.

Method rows: ``socialnav_map`` and, for each row, ``socialnav_map/released_<row>`` (that row's
released value, everything else snmap's), paired on the same episodes; then
``socialnav_map/released`` (every row at once). Benchmark rows: ``astar`` and ``orca_falcon`` on the
preset as it is and with one released rule switched on (``--env``), each in ``OUT/benchmark/<row>``.
Writes ``OUT/departures.md``: one line per row with the paired effect on SR, H-Coll and Final
(x100, mean and 95% interval). Every run resumes from its finished points.
"""

from __future__ import annotations

import argparse
import copy
import pathlib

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
}
BENCH_ALL = [v for row in BENCH_ROWS.values() for v in row[2]]
BENCH_METHODS = ["astar", "orca_falcon"]
METRICS = ("SR", "H_Coll", "Final")


def _cell(d) -> str:
    return f"{100 * d['mean']:+.2f} [{100 * d['ci95'][0]:+.2f}, {100 * d['ci95'][1]:+.2f}]"


def _abs(s) -> str:
    return f"{100 * s['mean']:.2f}"


def method_table(doc) -> str:
    m = doc["methods"]
    head = ("| row | paper's text | released code | snmap default | SR | H-Coll | Final |\n"
            "|---|---|---|---|---|---|---|")
    lines = [head]
    for row, (paper, rel, ours) in METHOD_ROWS.items():
        name = f"socialnav_map/released_{row}"
        if name not in m or "paired_vs" not in m[name]:
            continue
        d = m[name]["paired_vs"]["socialnav_map"]
        lines.append(f"| {row} | {paper} | {rel} | {ours} | " + " | ".join(_cell(d[k]) for k in METRICS) + " |")
    if "socialnav_map/released" in m:
        d = m["socialnav_map/released"]["paired_vs"]["socialnav_map"]
        lines.append("| all (socialnav_map/released) | | | | " + " | ".join(_cell(d[k]) for k in METRICS) + " |")
    full = m["socialnav_map"]
    lines.append(f"\nPaired differences (x100, 95% normal interval) from `socialnav_map` on the same "
                 f"{doc['episodes']} x {len(doc['seeds'])} episodes (SR {_abs(full['SR'])}, H-Coll "
                 f"{_abs(full['H_Coll'])}, Final {_abs(full['Final'])}).")
    return "\n".join(lines)


def _per_episode(folder: pathlib.Path):
    """{method: {(seed, episode): {metric: value}}} from a run's episodes.csv."""
    import csv

    per = {}
    for r in csv.DictReader((folder / "episodes.csv").read_text().splitlines()):
        per.setdefault(r["method"], {})[(int(r["seed"]), int(r["episode"]))] = {k: float(r[k]) for k in METRICS}
    return per


def bench_table(out: pathlib.Path) -> str:
    """One line per (benchmark row, method): H-Coll as is and with the rule, and the paired
    difference of H-Coll and Final (x100, 95% interval) over the episodes both runs hold (the same
    keys: the same layouts, starts, goals and routes; the rule changes what happens in them)."""
    import numpy as np

    from experiments.stats import paired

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


def finished_doc(args, methods):
    """The paired summary of the methods whose points (``evaluate``'s, in ``OUT/points``) have all
    their seeds finished, without running anything: for ``--table-only`` while a run goes on."""
    import numpy as np

    from experiments import stats
    from experiments.evaluate import build_env, fingerprint, load_point
    from sncore.config import parse_set

    env = build_env(args)
    fp = fingerprint(env, args.episodes, parse_set(args.set))
    seeds = [args.seed + k for k in range(args.seeds)]
    per = {}
    for m in methods:
        parts = []
        for s in seeds:
            f = pathlib.Path(args.out) / "points" / f"{m.replace('/', '_')}-seed{s}-{fp}.npz"
            parts.append(load_point(f, args.episodes) if f.exists() else None)
        if all(p is not None for p in parts):
            per[m] = {k: np.concatenate([p["metrics"][k] for p in parts]) for k in stats.METRICS}
    seed_of = np.repeat(seeds, args.episodes)
    doc = {"episodes": args.episodes, "seeds": seeds, "methods": {}}
    ref = methods[0]
    for m, v in per.items():
        doc["methods"][m] = {k: stats.summarise(v[k], seed_of) for k in stats.METRICS}
        if m != ref and ref in per:
            doc["methods"][m]["paired_vs"] = {ref: {k: stats.paired(v[k], per[ref][k], seed_of) for k in stats.METRICS}}
    return doc


def run(args) -> int:
    from experiments.evaluate import check_common, run_evaluation, write_atomic
    from experiments.hosts import is_main
    from sncore.policy import DEPARTURES

    out = pathlib.Path(args.out)
    if args.part in ("method", "all"):
        methods = ["socialnav_map"] + [f"socialnav_map/released_{k}" for k in DEPARTURES]
        if args.whole:
            methods.append("socialnav_map/released")
        if args.table_only:
            doc = finished_doc(args, methods)
            if "socialnav_map" in doc["methods"]:
                write_atomic(out / "departures.md", method_table(doc) + "\n")
                print(method_table(doc))
        else:
            a = copy.copy(args)
            a.paired_with = "socialnav_map"
            check_common(a, methods)
            doc = run_evaluation(a, methods, label="departures")
            if is_main():
                write_atomic(out / "departures.md", method_table(doc) + "\n")
    if args.part in ("benchmark", "all") and args.table_only:
        write_atomic(out / "benchmark.md", bench_table(out) + "\n")
        print(bench_table(out))
    elif args.part in ("benchmark", "all"):
        for row, envs in [("default", []), *((r, v[2]) for r, v in BENCH_ROWS.items()), ("released", BENCH_ALL)]:
            a = copy.copy(args)
            a.env = list(args.env) + envs
            a.out = str(out / "benchmark" / row)
            a.paired_with = "astar"
            check_common(a, BENCH_METHODS)
            run_evaluation(a, BENCH_METHODS, label=f"benchmark departure {row}")
        if is_main():
            write_atomic(out / "benchmark.md", bench_table(out) + "\n")
    return 0


def add_parser(sub):
    from experiments.evaluate import add_common

    p = sub.add_parser("departures", help="snmap's departures from the released method and benchmark, one at a time",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--part", choices=["method", "benchmark", "all"], default="all", help="which rows to run")
    p.add_argument("--whole", action="store_true", help="also run socialnav_map/released (every method row at once)")
    p.add_argument("--table-only", action="store_true", help="write the tables from what has finished; run nothing")
    p.add_argument("--out", default="runs/departures", help="output folder (rerun with the same arguments to resume)")
    add_common(p)
    p.set_defaults(func=run, episodes=1000)
