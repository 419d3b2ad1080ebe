"""``snmap train-ppo``: train the PPO baseline with brax PPO on the simulator (CPU is enough).

Writes to ``--out``: ``params.npz`` + ``config.json`` (loadable by ``snmap evaluate --methods ppo
--params DIR``; the latest evaluation's params are written as each lands, atomically),
``curve.csv`` and ``curve.png`` (the evaluation score against env steps and wall time).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import pathlib
import sys
import time

from experiments.files import write_figure, write_json, write_npz, write_text
from experiments.progress import Progress
from sncore.fields import check_range

__all__ = ["TRAIN_DEFAULTS", "train"]

# brax PPO settings of the shipped params (2-core CPU): 128 environments, 32-step unrolls, 8
# minibatches of 128 x 32 steps, 4 passes per batch, fresh episodes for every env 3x per eval
TRAIN_DEFAULTS = {"num_envs": 128, "unroll_length": 32, "batch_size": 128, "num_minibatches": 8,
                  "num_updates_per_batch": 4, "learning_rate": 3e-4, "entropy_cost": 1e-2, "discounting": 0.99,
                  "gae_lambda": 0.95, "clipping_epsilon": 0.2, "reward_scaling": 1.0, "max_grad_norm": 0.5,
                  "num_resets_per_eval": 3, "num_eval_envs": 128, "deterministic_eval": True}

CURVE_COLS = ["env_steps", "wall_s", "episode_reward", "success", "collision", "progress_m", "psc_steps",
              "episode_length"]


def _curve_row(step, wall, m):
    g = lambda k: float(m.get(k, float("nan")))
    return [int(step), round(wall, 2), g("eval/episode_reward"), g("eval/episode_success"),
            g("eval/episode_collision"), g("eval/episode_progress_m"), g("eval/episode_psc"),
            g("eval/avg_episode_length")]


def _plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.4))
    steps = [r[0] / 1e6 for r in rows]
    wall = [r[1] / 60 for r in rows]
    for a, x, xl in ((ax[0], steps, "env steps (millions)"), (ax[1], wall, "wall time (min)")):
        a.plot(x, [100 * r[3] for r in rows], "o-", label="success %")
        a.plot(x, [100 * r[4] for r in rows], "s-", label="human collision %")
        a.set_xlabel(xl)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("evaluation episodes (%)")
    ax[1].legend(loc="best", fontsize=8)
    fig.tight_layout()
    write_figure(fig, path, dpi=110)
    plt.close(fig)


def train(env, pcfg, timesteps: int, out, seed: int = 0, evals: int = 10, episode_length: int | None = None,
          **overrides):
    """Train with ``brax.training.agents.ppo.train`` on ``envs.baselines.ppo.training_env(env,
    pcfg)``; write params, config and the curve to ``out``. Returns the final eval metrics."""
    import jax
    from brax.training.agents.ppo import train as ppo_train

    from envs.baselines import ppo

    kw = dict(TRAIN_DEFAULTS, **overrides)
    tenv = ppo.training_env(env, pcfg)
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    t0, c0 = time.time(), time.process_time()
    meta = {"command": "snmap " + " ".join(sys.argv[1:]) if sys.argv and "snmap" in sys.argv[0] else None,
            "timesteps": int(timesteps), "seed": seed, "brax_ppo": {k: v for k, v in kw.items()},
            "env": {"preset_config": _cfg_json(env.cfg)}}

    with Progress(timesteps, "train-ppo", unit="step") as bar:

        def progress(step, metrics):
            rows.append(_curve_row(step, time.time() - t0, metrics))
            buf = io.StringIO()
            w = csv.writer(buf)
            w.writerow(CURVE_COLS)
            w.writerows(rows)
            write_text(out / "curve.csv", buf.getvalue())
            bar.set(step)
            r = rows[-1]
            bar.note(f"eval SR {100 * r[3]:.0f}% coll {100 * r[4]:.0f}%")

        def save(step, make_policy, params):
            m = dict(meta, env_steps=int(step), wall_s=round(time.time() - t0, 1),
                     cpu_min=round((time.process_time() - c0) / 60, 1))
            save_params(out, pcfg, (params[0], params[1]), m)

        _, params, metrics = ppo_train.train(normalize_observations=True,
            environment=tenv, num_timesteps=int(timesteps), episode_length=episode_length or env.cfg.max_steps,
            num_evals=evals, seed=seed, network_factory=lambda obs, act, preprocess_observations_fn: (
                ppo.make_networks(pcfg)),
            progress_fn=progress, policy_params_fn=save, **kw)
        bar.set(timesteps)
    save(rows[-1][0] if rows else timesteps, None, params)
    jax.block_until_ready(params)
    if rows:
        _plot(rows, out / "curve.png")
    return metrics


def save_params(out_dir, pcfg, params, meta: dict | None = None) -> None:
    """``params`` = (normalizer, policy) as brax returns them; written to ``out_dir`` as
    ``params.npz`` (plain arrays, one per leaf, named by its path; no pickle) and ``config.json``
    (``envs.baselines.ppo.load_params`` reads them back); atomically."""
    from envs.baselines import ppo

    out_dir = pathlib.Path(out_dir)
    write_npz(out_dir / "params.npz", **ppo.flat_params({"normalizer": params[0], "policy": params[1]}))
    write_json(out_dir / "config.json", {"ppo": pcfg.to_json(), **(meta or {})}, indent=1)


def _cfg_json(cfg):
    import dataclasses

    return json.loads(json.dumps(dataclasses.asdict(cfg), default=str))


def run(args) -> int:
    from envs.baselines.ppo import PPOConfig
    from experiments.flags import build_env

    check_range("--timesteps", args.timesteps, 10_000, 10**9)
    check_range("--evals", args.evals, 1, 1000)
    if not 2 <= args.num_envs <= 4096 or args.num_envs % 2:
        raise ValueError(f"--num-envs must be even and in [2, 4096]; got {args.num_envs}")
    env = build_env(args)
    pcfg = PPOConfig(proximity=args.proximity)
    over = {"num_envs": args.num_envs}
    if args.num_envs != TRAIN_DEFAULTS["num_envs"]:
        over["batch_size"] = args.num_envs
        over["num_eval_envs"] = args.num_envs
    m = train(env, pcfg, args.timesteps, args.out, seed=args.seed, evals=args.evals, **over)
    sr = float(m.get("eval/episode_success", float("nan")))
    print(f"train-ppo: final evaluation success {100 * sr:.1f}% ; params in {args.out}")
    return 0


def add_parser(sub):
    p = sub.add_parser("train-ppo", help="train the PPO baseline (brax PPO) on the simulator",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--timesteps", type=int, default=4_000_000, help="environment steps")
    p.add_argument("--out", default="runs/ppo", help="output folder (params, curve)")
    p.add_argument("--proximity", action="store_true",
                   help="ppo_proximity: also observe the nearest humans' relative positions")
    p.add_argument("--evals", type=int, default=10, help="evaluations (curve points) during training")
    p.add_argument("--num-envs", type=int, default=TRAIN_DEFAULTS["num_envs"], help="parallel environments")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="socialnav_map", help="benchmark preset to train on")
    p.add_argument("--scenario", default="apartments", help="scenario to train on")
    p.set_defaults(func=run, map=None, map_resolution=0.05, humans=None, humans_react=False, humans_in_view=False)
