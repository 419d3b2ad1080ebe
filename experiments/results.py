"""A run's results: summaries, the results folder's files, and reading a folder back.

``summarise_run`` turns per-(method, seed) results into the results document (results.json:
each metric's mean, intervals and per-seed means, paired differences, each method's resolved
settings, the code version, the run itself); ``write_folder`` writes results.json, results.md,
table.md, table.tex and episodes.csv atomically; ``load_results`` reads a folder's per-episode
rows and configuration back (``snmap compare``).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import json
import pathlib
import subprocess

import numpy as np

import sncore
from experiments import stats
from experiments.files import write_json, write_npz, write_text
from envs.metrics import OUTCOMES, SOCIAL
from experiments.stats import EXTRA, METRICS

__all__ = ["DISTURB", "Results", "caption", "code_version", "episodes_csv", "load_results", "report", "save_trajectories",
           "summarise_metric", "summarise_run", "write_folder"]

# how far the robot moves people off their way (humans that react to it; 0 for the others)
DISTURB = ["H_dev_m", "H_extra_m"]
ROOT = pathlib.Path(__file__).resolve().parents[1]
CODE_DIRS = ("sncore", "envs", "experiments")


@dataclasses.dataclass
class Results:
    """What ``experiments.run.evaluate_run`` returns: the ``run``, the results document (``doc``, as
    results.json), per-episode metrics by label (``per[label][metric]``: [episodes x seeds], seed
    by seed), each episode's ``ok`` and ``redraws`` (``raw[label]``), the seed of each episode
    (``seed_of``) and, per label and seed, the ``run_episodes`` result (``outs[label][seed]``;
    loaded points hold metrics, ``ok`` and ``redraws`` only)."""

    run: object
    doc: dict
    per: dict
    raw: dict
    seed_of: np.ndarray
    outs: dict


@functools.lru_cache(maxsize=1)
def _source():
    """(digest of snmap's own source files, commit, whether they differ from it) of this install;
    commit and the flag are None outside a git checkout (an installed wheel)."""
    h = hashlib.sha256()
    for d in CODE_DIRS:
        for f in sorted((ROOT / d).rglob("*.py")):
            h.update(str(f.relative_to(ROOT)).encode() + b"\0" + f.read_bytes() + b"\0")
    commit = dirty = None
    if (ROOT / ".git").exists():
        try:
            commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                                    check=True, timeout=10).stdout.strip()
            status = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--", *CODE_DIRS, "pyproject.toml"],
                                    capture_output=True, text=True, check=True, timeout=10).stdout
            dirty = bool(status.strip())
        except (OSError, subprocess.SubprocessError):
            commit = dirty = None
    return h.hexdigest()[:12], commit, dirty


def code_version(methods=()) -> dict:
    """Which code made a results folder: snmap's version, its commit and whether the code files
    (sncore, envs, experiments, pyproject.toml) had uncommitted changes (None outside a checkout),
    the digest of snmap's own source, jax and jaxlib, the backend, and the numerics versions (or
    source digests) of the simulator and of every method in ``methods``."""
    import importlib.metadata

    import jax
    import jaxlib

    try:
        version = importlib.metadata.version("snmap")
    except importlib.metadata.PackageNotFoundError:
        version = sncore.__version__
    digest, commit, dirty = _source()
    numerics = {}
    for m in methods:
        numerics.update(m.code())
    return {"snmap": version, "commit": commit, "uncommitted_changes": dirty, "source_digest": digest,
            "jax": jax.__version__, "jaxlib": jaxlib.__version__, "backend": jax.default_backend(),
            "numerics": numerics}


# quantities undefined in some episodes (+inf there): summarised over the others
PARTIAL = ("min_human_m", "time_to_goal_steps")


def summarise_metric(name, x, seed_of) -> dict:
    """``stats.summarise``, except that ``min_human_m`` (+inf in an episode without a human at any
    step: no humans, or a replayed crowd that never came) and ``time_to_goal_steps`` (+inf in a
    failure) are summarised over the episodes where they are defined; ``episodes`` says how many.
    No NaN or infinity reaches results.json."""
    if name not in PARTIAL:
        return stats.summarise(x, seed_of)
    x, seed_of = np.asarray(x, np.float64), np.asarray(seed_of)
    fin = np.isfinite(x)
    if not fin.any():
        return {"mean": None, "episodes": 0}
    return stats.summarise(x[fin], seed_of[fin]) | {"episodes": int(fin.sum())}


def summarise_run(run, env, methods, outs):
    """The ``Results`` of ``run`` from ``outs`` ({label: {seed: run_episodes result or loaded
    point}}) and its resolved ``methods``."""
    labels = run.labels
    seeds = list(run.seeds)
    seed_of = np.repeat(seeds, run.episodes)
    # the disturbance measures where every point holds them (points written before them do not)
    extra = EXTRA + [k for k in DISTURB if all(k in outs[m][s]["metrics"] for m in labels for s in seeds)] + SOCIAL
    per = {m: {k: np.concatenate([outs[m][s]["metrics"][k] for s in seeds]) for k in METRICS + extra} for m in labels}
    raw = {m: {k: np.concatenate([outs[m][s][k] for s in seeds]) for k in ("ok", "redraws")} for m in labels}
    summary = {}
    for m in labels:
        summary[m] = {k: summarise_metric(k, per[m][k], seed_of) for k in METRICS + extra}
        summary[m]["valid_episode_fraction"] = float(raw[m]["ok"].mean())
        summary[m]["redrawn_episodes"] = int((raw[m]["redraws"] > 0).sum())
    ref = run.paired_with
    if ref:
        for m in labels:
            if m != ref:
                summary[m]["paired_vs"] = {ref: {k: stats.paired(per[m][k], per[ref][k], seed_of) for k in METRICS}}
                summary[m]["outcome_transitions"] = {ref: {
                    "rows": ref, "columns": m, "outcomes": list(OUTCOMES),
                    "counts": stats.transitions(per[ref]["outcome"], per[m]["outcome"], len(OUTCOMES))}}
    params = {spec.label: spec.params for spec in run.methods if spec.params is not None}
    doc = {"episodes": run.episodes, "seeds": seeds, "preset": run.env.preset,
           **({"params": params} if params else {}),
           "scenario": {"name": run.env.scenario, "map": run.env.map, "config": dataclasses.asdict(env.cfg)},
           "settings": {spec.label: {"method": m.name, **m.resolved(env)} for spec, m in zip(run.methods, methods)},
           "methods": summary, "code": code_version(methods), "run": run.to_json()}
    return Results(run=run, doc=doc, per=per, raw=raw, seed_of=seed_of, outs=outs)


def caption(res) -> str:
    run = res.run
    n = len(run.seeds)
    return (f"{run.command}: {run.episodes} episodes x {n} seed(s), preset {run.env.preset}, scenario "
            f"{run.env.scenario} (x100" + (", mean ± std over seeds)" if n > 1 else ")"))


def report(res) -> str:
    """The table, the intervals and (with a reference method) the paired differences, Markdown."""
    summary = res.doc["methods"]
    full = stats.markdown_table(summary, len(res.run.seeds)) + "\n\n" + stats.intervals_table(summary)
    if res.run.paired_with and len(summary) > 1:
        full += "\n\n" + stats.paired_table(summary, res.run.paired_with)
        for m, s in summary.items():
            for ref, t in s.get("outcome_transitions", {}).items():
                full += (f"\n\nOutcomes, paired episode by episode ({ref}'s in rows, {m}'s in columns):\n\n"
                         + stats.transition_table(t["counts"], t["outcomes"], ref, m))
    return full


def write_folder(folder, res) -> None:
    """results.json, episodes.csv, table.md, table.tex and results.md of ``res`` in ``folder``."""
    folder = pathlib.Path(folder)
    summary = res.doc["methods"]
    write_json(folder / "results.json", res.doc)
    write_text(folder / "episodes.csv", episodes_csv(res.per, res.raw, res.seed_of, res.run.episodes))
    write_text(folder / "table.md", stats.markdown_table(summary, len(res.run.seeds)) + "\n")
    write_text(folder / "table.tex", stats.latex_table(summary, len(res.run.seeds), caption=caption(res)))
    write_text(folder / "results.md", report(res) + "\n")


def episodes_csv(per, raw, seed_of, episodes: int) -> str:
    """One row per (method, seed, episode): the per-episode metrics (fractions) and redraws."""
    first = next(iter(per.values()), {})
    cols = METRICS + EXTRA + [k for k in DISTURB if k in first] + [k for k in SOCIAL if k in first]
    lines = ["method,seed,episode," + ",".join(cols) + ",redraws"]
    for m in per:
        for i in range(len(per[m]["SR"])):
            lines.append(f"{m},{seed_of[i]},{i % episodes}," + ",".join(f"{float(per[m][k][i]):.6g}" for k in cols)
                         + f",{int(raw[m]['redraws'][i])}")
    return "\n".join(lines) + "\n"


def save_trajectories(path, out, env):
    """``--save-episodes``: a recorded ``run_episodes`` result as one compressed .npz (the map,
    starts, goals, the robot's and the humans' trajectories, actions, outcomes)."""
    write_npz(path, compressed=True, occupancy=out["occupancy"], resolution_m=np.float32(env.res),
              origin_m=np.zeros(2, np.float32), start=out["start"], goal=out["goal"],
              geodesic_m=out["geodesic_m"], robot=out["robot"], humans=out["humans"], human_present=out["present"],
              human_valid=out["human_valid"], steps=out["steps"], actions=out["actions"],
              success=out["success"], human_collision=out["collided"])


# configuration fields removed from the simulator, at the value every run had: left out when
# two folders' configurations are compared
REMOVED_FIELDS = {"humans_in_view_only": False}


def load_results(folder) -> tuple[dict, dict]:
    """(rows, config) of a results folder: rows[method][(seed, episode)] = {column: float} from
    ``episodes.csv``; config = results.json's scenario config and preset ({} without the file)."""
    folder = pathlib.Path(folder)
    path = folder / "episodes.csv"
    if not path.is_file():
        raise ValueError(f"{folder}: no episodes.csv (a folder written by snmap evaluate, ablation or sweep)")
    rows: dict = {}
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [k for k in ("method", "seed", "episode") + tuple(METRICS) if k not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {missing}")
        for line, r in enumerate(reader, start=2):
            try:
                key = (int(r["seed"]), int(r["episode"]))
                vals = {k: float(v) for k, v in r.items() if k not in ("method", "seed", "episode") and v != ""}
            except ValueError as e:
                raise ValueError(f"{path} line {line}: {e}") from None
            rows.setdefault(r["method"], {})[key] = vals
    config = {}
    res = folder / "results.json"
    if res.is_file():
        doc = json.loads(res.read_text())
        config = {"preset": doc.get("preset"), **(doc.get("scenario") or {}).get("config", {})}
        for k, v in REMOVED_FIELDS.items():
            if config.get(k, v) == v:
                config.pop(k, None)
    return rows, config
