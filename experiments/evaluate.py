"""``snmap evaluate``: run methods on the same episodes, print a paper-style table, write JSON."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import pathlib

import numpy as np

from experiments.progress import Progress

METRICS = ["SR", "SPL", "PSC", "H_Coll", "Final"]
EXTRA = ["path_m", "steps", "min_human_m", "wall_bumps"]


def method_registry():
    """Name -> factory(env) -> Policy."""
    from envs.baselines import astar, socialnav_map
    from sncore.policy import VARIANTS

    reg = {
        "astar": lambda env, hyper=None: astar(env.res, env.cfg.robot.radius_m, env.cfg.success_m,
                                               env.cfg.robot.turn_deg),
    }
    for name in VARIANTS:
        reg[name] = (lambda v: lambda env, hyper=None: socialnav_map(_policy_static(env), hyper, v))(name)
    return reg


def _policy_static(env):
    from sncore.config import PolicyConfig

    return PolicyConfig.for_env(env.cfg)


def build_env(args):
    from envs.config import preset, scenario_config
    from envs.env import SocialNavEnv
    from envs.floorplan import load_map_file

    cfg = preset(getattr(args, "preset", None) or "socialnav_map", scenario=args.scenario)
    heights = None
    if args.map:
        heights = load_map_file(args.map, args.map_resolution)
        scene = scenario_config(args.scenario, resolution_m=args.map_resolution,
                                size_m=max(heights.shape) * args.map_resolution)
        cfg = dataclasses.replace(cfg, scene=scene)
    if args.humans is not None and not 0 <= args.humans <= 16:
        raise ValueError(f"--humans must be in [0, 16]; got {args.humans}")
    hum = cfg.humans
    if args.humans is not None:
        hum = dataclasses.replace(hum, fixed_count=args.humans, max_humans=max(args.humans, 1), min_humans=0)
    if getattr(args, "humans_react", False):
        hum = dataclasses.replace(hum, react_to_robot=True)
    cfg = dataclasses.replace(cfg, humans=hum, humans_in_view_only=getattr(args, "humans_in_view", False))
    env = SocialNavEnv(cfg, heights=heights)
    if heights is not None:
        _policy_static(env)  # the policy's map must hold the scene: a clear error otherwise
        _check_map_has_episodes(env)
    return env


def _check_map_has_episodes(env):
    import jax

    from envs.episode import sample_episode

    ep = jax.jit(lambda k: sample_episode(k, env.fixed, env.cfg, env.res))(jax.random.PRNGKey(0))
    if not bool(ep.ok):
        raise ValueError("--map: no reachable start/goal pair with the robot's footprint clear "
                         f"at geodesic distance in [{env.cfg.scene.geodesic_min_m}, "
                         f"{env.cfg.scene.geodesic_max_m}] m")


def episode_keys(seed: int, episodes: int):
    """Episode i of a run with ``seed`` uses key fold_in(PRNGKey(seed), i): [E, 2]."""
    import jax

    return jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed), i))(np.arange(episodes))


def evaluate(env, methods, episodes: int, seed: int, batch: int, save_dir=None, hyper=None):
    """Run each method on episodes 0..E-1 (key fold_in(PRNGKey(seed), i)); per-episode metrics.

    ``batch`` episodes are in flight at a time; a finished one hands its slot to the next.
    Returns {method: (per-episode metrics, raw results)}."""
    from envs.rollout import run_episodes

    reg = method_registry()
    keys = episode_keys(seed, episodes)
    results = {}
    for name in methods:
        policy = reg[name](env, hyper)
        with Progress(episodes, f"evaluate {name}") as bar:
            out = run_episodes(env, policy, keys, slots=batch, record=save_dir is not None,
                               on_progress=bar.set)
        results[name] = (out["metrics"], out)
        if save_dir is not None:
            _save(save_dir / f"episodes-{name.replace('/', '_')}.npz", [out], env)
    return results


def _save(path, chunks, env):
    cat = lambda k: np.concatenate([c[k] for c in chunks])  # noqa: E731
    np.savez_compressed(
        path, occupancy=cat("occupancy"), resolution_m=np.float32(env.res),
        origin_m=np.zeros(2, np.float32), start=cat("start"), goal=cat("goal"),
        geodesic_m=cat("geodesic_m"), robot=cat("robot"), humans=cat("humans"),
        human_valid=cat("human_valid"), steps=cat("steps"), actions=cat("actions"),
        success=cat("success"), human_collision=cat("collided"))


def write_atomic(path, text: str):
    """Write a file so that a killed run leaves the old file or the new one, never half."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def markdown_table(summary) -> str:
    head = "| method | " + " | ".join(METRICS) + " |\n|---|" + "---|" * len(METRICS)
    rows = [f"| {m} | " + " | ".join(f"{100 * s[k]['mean']:.2f}" for k in METRICS) + " |"
            for m, s in summary.items()]
    return "\n".join([head] + rows)


def run(args) -> int:
    from envs.metrics import aggregate

    methods = [m for m in args.methods.split(",") if m]
    reg = method_registry()
    bad = [m for m in methods if m not in reg]
    if not methods or bad:
        raise ValueError(f"--methods must list names from {sorted(reg)}; got {args.methods!r}")
    if not 1 <= args.episodes <= 1_000_000:
        raise ValueError(f"--episodes must be in [1, 1000000]; got {args.episodes}")
    if args.paired_with and args.paired_with not in methods:
        raise ValueError(f"--paired-with must be one of --methods {methods}; got {args.paired_with!r}")
    if not 1 <= args.batch <= 4096:
        raise ValueError(f"--batch must be in [1, 4096]; got {args.batch}")
    from sncore.config import PolicyConfig, parse_set

    hyper = parse_set(args.set).validate(PolicyConfig())
    env = build_env(args)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = evaluate(env, methods, args.episodes, args.seed, args.batch,
                   save_dir=out if args.save_episodes else None, hyper=hyper)
    summary = {m: aggregate({k: per[k] for k in METRICS + EXTRA}) for m, (per, _) in res.items()}
    for m, (_, raw) in res.items():
        summary[m]["valid_episode_fraction"] = float(raw["ok"].mean())
        summary[m]["redrawn_episodes"] = int((raw["redraws"] > 0).sum())
    doc = {"episodes": args.episodes, "seeds": [args.seed], "preset": args.preset,
           "scenario": {"name": args.scenario, "map": args.map,
                        "config": dataclasses.asdict(env.cfg)},
           "hyperparameters": {k: (v.item() if hasattr(v, "item") else v)
                               for k, v in dataclasses.asdict(hyper).items()},
           "methods": summary}
    ref = args.paired_with
    if ref:
        for m, (per, _) in res.items():
            if m != ref:
                summary[m]["paired_vs"] = {ref: {k: paired_difference(per[k], res[ref][0][k]) for k in METRICS}}
    write_atomic(out / "results.json", json.dumps(doc, indent=2))
    write_atomic(out / "episodes.csv", episodes_csv(res))
    table = markdown_table(summary)
    if ref and len(res) > 1:
        table += "\n\n" + paired_table(summary, ref)
    write_atomic(out / "results.md", table + "\n")
    print(f"\n{args.episodes} episodes, preset {args.preset}, scenario {args.scenario}, seed {args.seed} (x100)\n")
    print(table)
    return 0


def paired_difference(a, b) -> dict:
    """Mean of a - b over the same episodes, its 95% interval (normal approximation) and the
    two-sided p-value of the paired test (normal approximation to the t test)."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    n = len(d)
    mean = float(d.mean())
    se = float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else 0.0
    p = 1.0 if se == 0.0 else float(math.erfc(abs(mean / se) / math.sqrt(2.0)))
    if se == 0.0 and mean != 0.0:
        p = 0.0
    return {"mean": mean, "ci95": [mean - 1.96 * se, mean + 1.96 * se], "p": p}


def paired_table(summary, ref: str) -> str:
    head = (f"Paired difference from {ref} (same episodes, x100, [95% interval], p):\n\n| method | "
            + " | ".join(METRICS) + " |\n|---|" + "---|" * len(METRICS))
    rows = []
    for m, s in summary.items():
        if "paired_vs" not in s:
            continue
        d = s["paired_vs"][ref]
        rows.append(f"| {m} | " + " | ".join(
            f"{100 * d[k]['mean']:+.2f} [{100 * d[k]['ci95'][0]:+.2f}, {100 * d[k]['ci95'][1]:+.2f}] p={d[k]['p']:.3g}"
            for k in METRICS) + " |")
    return "\n".join([head] + rows)


def episodes_csv(res) -> str:
    """One row per (method, episode): the per-episode metrics (fractions) and redraws."""
    cols = METRICS + EXTRA
    lines = ["method,episode," + ",".join(cols) + ",redraws"]
    for m, (per, raw) in res.items():
        for i in range(len(per["SR"])):
            lines.append(f"{m},{i}," + ",".join(f"{float(per[k][i]):.6g}" for k in cols) + f",{int(raw['redraws'][i])}")
    return "\n".join(lines) + "\n"


def add_parser(sub):
    p = sub.add_parser("evaluate", help="evaluate methods on the simulator",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--methods", default="astar", help="comma-separated method names")
    p.add_argument("--episodes", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/evaluate", help="output folder")
    p.add_argument("--preset", default="socialnav_map",
                   help="benchmark preset: socialnav_map, falcon, falcon2024 or fast_crowd (README: Presets)")
    p.add_argument("--scenario", default="apartments", help="apartments or buildings")
    p.add_argument("--map", default=None, help="floor plan file: PNG (dark = wall) or .npy bool (True = wall)")
    p.add_argument("--map-resolution", type=float, default=0.05, help="metres per cell of --map")
    p.add_argument("--humans", type=int, default=None, help="humans per episode (default: by free area, 2-6)")
    p.add_argument("--humans-react", action="store_true",
                   help="humans wait while the robot is close ahead (default: they ignore it, as in the paper)")
    p.add_argument("--humans-in-view", action="store_true",
                   help="observe only humans in the camera's view, in range and unoccluded (default: all, as the paper)")
    p.add_argument("--batch", type=int, default=32, help="episodes in flight at once (a finished one hands its slot to the next)")
    p.add_argument("--paired-with", default=None, metavar="METHOD",
                   help="also report each method's paired difference from METHOD (same episodes)")
    p.add_argument("--save-episodes", action="store_true", help="write DIR/episodes-<method>.npz")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="SocialNav-Map hyperparameter, e.g. --set r_human=0.3 --set alpha=0.7")
    p.set_defaults(func=run)
