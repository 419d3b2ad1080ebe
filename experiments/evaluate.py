"""``snmap evaluate``: run methods on the same episodes, print a paper-style table, write JSON."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib

import numpy as np

from experiments.hosts import agree, is_main
from experiments.methods import _policy_static, method_registry, parse_params
from experiments.progress import Progress
from experiments.stats import METRICS

EXTRA = ["path_m", "steps", "min_human_m", "wall_bumps"]


def build_env(args):
    from envs.config import apply_overrides, preset, scenario_config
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
    if cfg.scene.scenario == "ethucy":  # replayed crowds: as many of the recording's pedestrians as fit
        hum = dataclasses.replace(hum, max_humans=16 if args.humans is None else max(args.humans, 1), min_humans=0)
    elif args.humans is not None:
        hum = dataclasses.replace(hum, fixed_count=args.humans, max_humans=max(args.humans, 1), min_humans=0)
    if getattr(args, "humans_react", False):
        hum = dataclasses.replace(hum, react_to_robot=True)
    cfg = dataclasses.replace(cfg, humans=hum, humans_in_view_only=getattr(args, "humans_in_view", False))
    try:
        cfg = apply_overrides(cfg, getattr(args, "env", None))
    except ValueError as e:
        raise ValueError(f"--env: {e}") from None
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


def evaluate(env, methods, episodes: int, seed: int, batch: int, save_dir=None, hyper=None, tag: str = "",
             params=None, points_dir=None, fingerprint: str = ""):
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
            fp = fingerprint + _params_digest(name, params)
            point = pathlib.Path(points_dir) / f"{name.replace('/', '_')}-seed{seed}-{fp}.npz"
            out = load_point(point, episodes) if point.exists() else None
            if agree(int(out is not None), f"finished points ({point.name})"):
                print(f"{name} seed {seed}: {episodes} episodes loaded from {point}")
                results[name] = (out["metrics"], out)
                continue
        policy = reg[name](env, hyper)
        with Progress(episodes, f"{name} seed {seed}") as bar:
            out = run_episodes(env, policy, keys, slots=batch, record=save_dir is not None,
                               on_progress=bar.set)
        results[name] = (out["metrics"], out)
        if point is not None and is_main():
            point.parent.mkdir(parents=True, exist_ok=True)
            tmp = point.with_name(point.stem + ".tmp.npz")
            np.savez(tmp, **{f"m_{k}": np.asarray(v) for k, v in out["metrics"].items()},
                     **{f"r_{k}": np.asarray(out[k]) for k in ("ok", "redraws")})
            os.replace(tmp, point)
        if save_dir is not None and is_main():
            _save(save_dir / f"episodes-{name.replace('/', '_')}{tag}.npz", [out], env)
    return results


def load_point(path, episodes: int):
    """A finished (method, seed) written by ``evaluate``, or None when the file does not load
    (truncated by a kill, another layout or episode count): it is named on stderr and recomputed."""
    import sys
    import zipfile

    try:
        with np.load(path) as z:
            out = {"metrics": {k[2:]: z[k] for k in z.files if k.startswith("m_")},
                   **{k[2:]: z[k] for k in z.files if k.startswith("r_")}}
        if not set(METRICS + EXTRA) <= set(out["metrics"]) or {"ok", "redraws"} - set(out) \
                or any(len(v) != episodes for v in out["metrics"].values()):
            raise ValueError(f"not {episodes} episodes of every metric")
        return out
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        print(f"{path} does not load ({e.__class__.__name__}: {e}); it will be recomputed", file=sys.stderr)
        return None


class OutLock:
    """An exclusive lock on an output folder while a command runs (process 0 only in a run of
    several): a second snmap command writing into the same folder is refused in one line, instead
    of both interleaving their files. ``snmap`` releases it when the command ends; the OS when the
    process does (a killed run leaves no stale lock)."""

    _held: dict = {}

    @classmethod
    def take(cls, folder):
        import fcntl

        folder = pathlib.Path(folder).resolve()
        if not is_main() or folder in cls._held:
            return
        folder.mkdir(parents=True, exist_ok=True)
        f = open(folder / ".snmap.lock", "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            who = (f.read().strip().splitlines() or ["another process"])[-1]
            f.close()
            raise ValueError(f"{folder} is being written by another snmap command ({who}); "
                             "wait for it or use another --out") from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()}\n")
        f.flush()
        cls._held[folder] = f

    @classmethod
    def release_all(cls):
        """Release every folder this process holds (at the end of a command)."""
        for f in cls._held.values():
            f.close()
        cls._held.clear()


def _params_digest(name: str, params) -> str:
    """For a PPO method, a digest of the bytes of the params it will load (given or shipped)."""
    from experiments.methods import PPO_METHODS

    if name not in PPO_METHODS:
        return ""
    import hashlib

    from envs.baselines.ppo import default_path

    path = (params or {}).get(name) or default_path(name == "ppo_proximity")
    h = hashlib.sha256()
    for f in ("config.json", "params.npz"):
        h.update(pathlib.Path(path, f).read_bytes())
    return "-" + h.hexdigest()[:8]


def fingerprint(env, episodes: int, hyper) -> str:
    """A short digest of what decides an evaluation's per-episode results: the environment's
    configuration and map, the episode count and SocialNav-Map's hyperparameters (not the batch
    size: results do not depend on it). A PPO method's point adds its params' digest."""
    import hashlib

    h = hashlib.sha256()
    h.update(json.dumps(dataclasses.asdict(env.cfg), sort_keys=True, default=str).encode())
    if env.fixed is not None:
        h.update(np.asarray(env.fixed).tobytes())
    h.update(str(episodes).encode())
    h.update(json.dumps({k: (v.item() if hasattr(v, "item") else v) for k, v in dataclasses.asdict(hyper).items()},
                        sort_keys=True, default=str).encode())
    return h.hexdigest()[:12]


def _save(path, chunks, env):
    cat = lambda k: np.concatenate([c[k] for c in chunks])
    tmp = pathlib.Path(str(path) + ".tmp.npz")
    np.savez_compressed(
        tmp, occupancy=cat("occupancy"), resolution_m=np.float32(env.res),
        origin_m=np.zeros(2, np.float32), start=cat("start"), goal=cat("goal"),
        geodesic_m=cat("geodesic_m"), robot=cat("robot"), humans=cat("humans"), human_present=cat("present"),
        human_valid=cat("human_valid"), steps=cat("steps"), actions=cat("actions"),
        success=cat("success"), human_collision=cat("collided"))
    os.replace(tmp, path)


def write_atomic(path, text: str):
    """Write a file so that a killed run leaves the old file or the new one, never half
    (in process 0 only, in a run of several processes)."""
    if not is_main():
        return
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def check_common(args, methods):
    """Validate the flags shared by evaluate and ablation (one line naming the flag)."""
    if not 1 <= args.episodes <= 1_000_000:
        raise ValueError(f"--episodes must be in [1, 1000000]; got {args.episodes}")
    if not 1 <= args.seeds <= 100:
        raise ValueError(f"--seeds must be in [1, 100]; got {args.seeds}")
    if not 1 <= args.batch <= 4096:
        raise ValueError(f"--batch must be in [1, 4096]; got {args.batch}")
    if getattr(args, "paired_with", None) and args.paired_with not in methods:
        raise ValueError(f"--paired-with must be one of --methods {methods}; got {args.paired_with!r}")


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
    fp = fingerprint(env, args.episodes, hyper)
    for s in seeds:
        save = out if args.save_episodes else None
        per_seed.append(evaluate(env, methods, args.episodes, s, args.batch, save_dir=save, hyper=hyper,
                                 tag=f"-seed{s}" if len(seeds) > 1 else "", params=params,
                                 points_dir=out / "points", fingerprint=fp))
    seed_of = np.repeat(seeds, args.episodes)
    per = {m: {k: np.concatenate([r[m][0][k] for r in per_seed]) for k in METRICS + EXTRA} for m in methods}
    raw = {m: {k: np.concatenate([r[m][1][k] for r in per_seed]) for k in ("ok", "redraws")} for m in methods}
    summary = {}
    for m in methods:
        summary[m] = {k: summarise_metric(k, per[m][k], seed_of) for k in METRICS + EXTRA}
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
           "hyperparameters": {k: (v.item() if hasattr(v, "item") else v)
                               for k, v in dataclasses.asdict(hyper).items()},
           "methods": summary}
    write_atomic(out / "results.json", json.dumps(doc, indent=2))
    write_atomic(out / "episodes.csv", episodes_csv(per, raw, seed_of, args.episodes))
    table = stats.markdown_table(summary, len(seeds))
    write_atomic(out / "table.md", table + "\n")
    cap = (f"{label}: {args.episodes} episodes x {len(seeds)} seed(s), preset {args.preset}, "
           f"scenario {args.scenario} (x100" + (", mean ± std over seeds)" if len(seeds) > 1 else ")"))
    write_atomic(out / "table.tex", stats.latex_table(summary, len(seeds), caption=cap))
    full = table + "\n\n" + stats.intervals_table(summary)
    if ref and len(methods) > 1:
        full += "\n\n" + stats.paired_table(summary, ref)
    write_atomic(out / "results.md", full + "\n")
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
    cols = METRICS + EXTRA
    lines = ["method,seed,episode," + ",".join(cols) + ",redraws"]
    for m in per:
        for i in range(len(per[m]["SR"])):
            lines.append(f"{m},{seed_of[i]},{i % episodes}," + ",".join(f"{float(per[m][k][i]):.6g}" for k in cols)
                         + f",{int(raw[m]['redraws'][i])}")
    return "\n".join(lines) + "\n"


def add_common(p):
    """Flags shared by the commands that build an environment and evaluate on it."""
    p.add_argument("--episodes", type=int, default=256, help="episodes per seed")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--seeds", type=int, default=1, help="independent episode sets: seed, seed+1, ...")
    p.add_argument("--preset", default="socialnav_map",
                   help="benchmark preset: socialnav_map, falcon, falcon2024 or fast_crowd (README: Presets)")
    p.add_argument("--scenario", default="apartments",
                   help="apartments, buildings, or ethucy:DIR (the pedestrians of DIR's track file replayed "
                        "in an open area; e.g. ethucy:envs/data/ethucy/zara1)")
    p.add_argument("--map", default=None, help="floor plan file: PNG (dark = wall) or .npy bool (True = wall)")
    p.add_argument("--map-resolution", type=float, default=0.05, help="metres per cell of --map")
    p.add_argument("--humans", type=int, default=None, help="humans per episode (default: by free area, 2-6)")
    p.add_argument("--humans-react", action="store_true",
                   help="humans wait while the robot is close ahead (default: they ignore it, as in the paper)")
    p.add_argument("--humans-in-view", action="store_true",
                   help="observe only humans in the camera's view, in range and unoccluded (default: all, as the paper)")
    p.add_argument("--batch", type=int, default=32, help="episodes in flight at once (a finished one hands its slot to the next)")
    p.add_argument("--save-episodes", action="store_true", help="write DIR/episodes-<method>.npz")
    p.add_argument("--env", action="append", default=[], metavar="FIELD=VALUE",
                   help="simulator setting over the preset's, e.g. --env humans.avoidance=repel "
                        "--env robot.body_length_m=1.1 --env geodesic_metrics=true --env astar_tolerance_deg=15 "
                        "(docs: the benchmark's departures)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="SocialNav-Map hyperparameter, e.g. --set r_human=0.3 --set alpha=0.7")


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
