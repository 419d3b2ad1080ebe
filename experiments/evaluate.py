"""``snmap evaluate``: run methods on the same episodes, print a paper-style table, write JSON."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib

import numpy as np

from experiments.files import OutLock, write_json, write_npz, write_text
from experiments.flags import add_common, build_env, check_common, pool_of, pool_suffix
from experiments.hosts import agree
from experiments.methods import method_registry, parse_params
from experiments.points import episode_keys, fingerprint, hyper_json, load_point, method_digest, point_path, save_point
from experiments.progress import Progress
from experiments.stats import EXTRA, METRICS

# how far the robot moves people off their way (humans that react to it; 0 for the others)
DISTURB = ["H_dev_m", "H_extra_m"]

__all__ = ["episodes_csv", "evaluate", "run", "run_evaluation", "summarise_metric"]


def evaluate(env, methods, episodes: int, seed: int, batch: int, save_dir=None, hyper=None, tag: str = "",
             params=None, points_dir=None, fingerprint: str = "", pool=None):
    """Run each method on episodes 0..E-1 (key fold_in(PRNGKey(seed), i)); per-episode metrics.

    ``batch`` episodes are in flight at a time; a finished one hands its slot to the next.
    ``params``: {PPO method: params folder}. With ``points_dir``, each finished (method, seed) is
    written there as it lands (named with ``fingerprint``, a digest of everything that decides
    the result) and a rerun loads it instead of running it again (not with ``save_dir``: the
    trajectories are not kept). Returns {method: (per-episode metrics, raw results)}."""
    from envs.rollout import run_episodes

    reg = method_registry(params)
    keys = episode_keys(seed, episodes)
    results = {}
    for name in methods:
        point = None
        if points_dir is not None and save_dir is None:
            point = point_path(points_dir, name, seed, fingerprint + method_digest(env, name, hyper, params))
            out = load_point(point, episodes) if point.exists() else None
            if agree(int(out is not None), f"finished points ({point.name})"):
                print(f"{name} seed {seed}: {episodes} episodes loaded from {point}")
                results[name] = (out["metrics"], out)
                continue
        policy = reg[name](env, hyper)
        with Progress(episodes, f"{name} seed {seed}") as bar:
            out = run_episodes(env, policy, keys, slots=batch, record=save_dir is not None,
                               on_progress=bar.set, pool=pool)
        results[name] = (out["metrics"], out)
        if point is not None:
            save_point(point, out)
        if save_dir is not None:
            save_trajectories(save_dir / f"episodes-{name.replace('/', '_')}{tag}.npz", out, env)
    return results


def save_trajectories(path, out, env):
    """``--save-episodes``: a recorded ``run_episodes`` result as one compressed .npz (the map,
    starts, goals, the robot's and the humans' trajectories, actions, outcomes)."""
    write_npz(path, compressed=True, occupancy=out["occupancy"], resolution_m=np.float32(env.res),
              origin_m=np.zeros(2, np.float32), start=out["start"], goal=out["goal"],
              geodesic_m=out["geodesic_m"], robot=out["robot"], humans=out["humans"], human_present=out["present"],
              human_valid=out["human_valid"], steps=out["steps"], actions=out["actions"],
              success=out["success"], human_collision=out["collided"])


def run_evaluation(args, methods, label: str = "evaluate"):
    """Evaluate ``methods`` on ``args.seeds`` episode sets; write results.json, results.md,
    table.md, table.tex and episodes.csv to ``args.out``; returns the results document."""
    from experiments import stats
    from sncore.config import PolicyConfig, parse_set

    hyper = parse_set(args.set).validate(PolicyConfig())
    params = parse_params(getattr(args, "params", None), methods)
    env = build_env(args)
    reg = method_registry(params)
    for m in methods:
        if m in params:
            reg[m](env)  # a bad --params folder fails here, before any episode runs
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    OutLock.take(out)
    seeds = [args.seed + k for k in range(args.seeds)]
    per_seed = []
    fp = fingerprint(env, args.episodes, hyper) + pool_suffix(args)
    for s in seeds:
        save = out if args.save_episodes else None
        per_seed.append(evaluate(env, methods, args.episodes, s, args.batch, save_dir=save, hyper=hyper,
                                 tag=f"-seed{s}" if len(seeds) > 1 else "", params=params,
                                 points_dir=out / "points", fingerprint=fp, pool=pool_of(args)))
    seed_of = np.repeat(seeds, args.episodes)
    # the disturbance measures where every point holds them (points written before them do not)
    extra = EXTRA + [k for k in DISTURB if all(k in r[m][0] for r in per_seed for m in methods)]
    per = {m: {k: np.concatenate([r[m][0][k] for r in per_seed]) for k in METRICS + extra} for m in methods}
    raw = {m: {k: np.concatenate([r[m][1][k] for r in per_seed]) for k in ("ok", "redraws")} for m in methods}
    summary = {}
    for m in methods:
        summary[m] = {k: summarise_metric(k, per[m][k], seed_of) for k in METRICS + extra}
        summary[m]["valid_episode_fraction"] = float(raw[m]["ok"].mean())
        summary[m]["redrawn_episodes"] = int((raw[m]["redraws"] > 0).sum())
    ref = getattr(args, "paired_with", None)
    if ref:
        for m in methods:
            if m != ref:
                summary[m]["paired_vs"] = {ref: {k: stats.paired(per[m][k], per[ref][k], seed_of) for k in METRICS}}
    doc = {"episodes": args.episodes, "seeds": seeds, "preset": args.preset,
           **({"params": params} if params else {}),
           "scenario": {"name": args.scenario, "map": args.map, "config": dataclasses.asdict(env.cfg)},
           "hyperparameters": hyper_json(hyper),
           "methods": summary}
    write_json(out / "results.json", doc)
    write_text(out / "episodes.csv", episodes_csv(per, raw, seed_of, args.episodes))
    table = stats.markdown_table(summary, len(seeds))
    write_text(out / "table.md", table + "\n")
    cap = (f"{label}: {args.episodes} episodes x {len(seeds)} seed(s), preset {args.preset}, "
           f"scenario {args.scenario} (x100" + (", mean ± std over seeds)" if len(seeds) > 1 else ")"))
    write_text(out / "table.tex", stats.latex_table(summary, len(seeds), caption=cap))
    full = table + "\n\n" + stats.intervals_table(summary)
    if ref and len(methods) > 1:
        full += "\n\n" + stats.paired_table(summary, ref)
    write_text(out / "results.md", full + "\n")
    print(f"\n{cap}\n")
    print(full)
    return doc


def run(args) -> int:
    methods = [m for m in args.methods.split(",") if m]
    reg = method_registry()
    bad = [m for m in methods if m not in reg]
    if not methods or bad:
        raise ValueError(f"--methods must list names from {sorted(reg)}; got {args.methods!r}")
    check_common(args, methods)
    run_evaluation(args, methods)
    return 0


def summarise_metric(name, x, seed_of) -> dict:
    """``stats.summarise``, except that ``min_human_m`` is summarised over the episodes that had a
    human at some step (it is +inf in the others: no humans, or a replayed crowd that never came);
    ``episodes`` says how many. No NaN or infinity reaches results.json."""
    from experiments import stats

    if name != "min_human_m":
        return stats.summarise(x, seed_of)
    x, seed_of = np.asarray(x, np.float64), np.asarray(seed_of)
    fin = np.isfinite(x)
    if not fin.any():
        return {"mean": None, "episodes": 0}
    return stats.summarise(x[fin], seed_of[fin]) | {"episodes": int(fin.sum())}


def episodes_csv(per, raw, seed_of, episodes: int) -> str:
    """One row per (method, seed, episode): the per-episode metrics (fractions) and redraws."""
    first = next(iter(per.values()), {})
    cols = METRICS + EXTRA + [k for k in DISTURB if k in first]
    lines = ["method,seed,episode," + ",".join(cols) + ",redraws"]
    for m in per:
        for i in range(len(per[m]["SR"])):
            lines.append(f"{m},{seed_of[i]},{i % episodes}," + ",".join(f"{float(per[m][k][i]):.6g}" for k in cols)
                         + f",{int(raw[m]['redraws'][i])}")
    return "\n".join(lines) + "\n"


def add_parser(sub):
    p = sub.add_parser("evaluate", help="evaluate methods on the simulator",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--methods", default="astar", help="comma-separated method names")
    p.add_argument("--out", default="runs/evaluate", help="output folder")
    p.add_argument("--params", action="append", default=[], metavar="DIR|METHOD=DIR",
                   help="trained PPO params (`snmap train-ppo --out DIR`) for ppo / ppo_proximity "
                        "(default: the shipped ones in envs/data/ppo)")
    p.add_argument("--paired-with", default=None, metavar="METHOD",
                   help="also report each method's paired difference from METHOD (same episodes)")
    add_common(p)
    p.set_defaults(func=run)
