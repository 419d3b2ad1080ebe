"""Episode keys and the finished points of a run: what makes a run resumable and reproducible.

Episode ``i`` of a run with ``seed`` is a pure function of ``fold_in(PRNGKey(seed), i)``. A finished
(method, seed) is written as a *point* (``OUT/points/<method>-seed<s>-<fingerprint>.npz``) the moment
it lands; a rerun with the same arguments loads it instead of running it again. The fingerprint is
a digest of everything that decides the per-episode results (the environment's configuration and
map, the episode count, the user's SocialNav-Map settings; each method adds its own digest,
``method_digest``), not the batch size: results do not depend on it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
import sys
import zipfile

import numpy as np

from experiments.files import write_npz
from experiments.stats import EXTRA, METRICS

__all__ = ["episode_keys", "fingerprint", "hyper_json", "load_point", "method_digest", "params_digest", "point_path",
           "save_point"]


def episode_keys(seed: int, episodes: int):
    """Episode i of a run with ``seed`` uses key fold_in(PRNGKey(seed), i): [E, 2]."""
    import jax

    return jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed), i))(np.arange(episodes))


def hyper_json(hyper) -> dict:
    """A Hyper (or any dataclass of scalars) as plain JSON values."""
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in dataclasses.asdict(hyper).items()}


# Simulator fields added after points were committed: left out of the digest while they hold the
# value that reproduces the simulator before them (group, field, that value).
ADDED_AT_DEFAULT = [("humans", "start_in_footprint", 0.0), (None, "observe", "oracle"),
                    (None, "obs_noise", "default")]


# Method fields added with SocialNav-Map+'s safety layer: left out of a method's digest while
# the layer is off (they cannot change its results), so that committed points keep their names.
SAFETY_FIELDS = ("safety", "safe_m", "safety_steps", "safe_min_speed", "safe_window")


# Method fields added later still: left out while they hold the value that reproduces the
# policy before them (field, that value).
HYPER_ADDED_AT_DEFAULT = (("turn_lock", True), ("safe_turn_toward", False))


def drop_inert_hyper(hp: dict, keep=()) -> dict:
    """``hp`` (a Hyper as a dict) without the fields that cannot change its results: SAFETY_FIELDS
    (bar ``keep``) while the layer is off, and the HYPER_ADDED_AT_DEFAULT fields at their value.
    What digests and stored configurations compare (in place; returned)."""
    for k, v in HYPER_ADDED_AT_DEFAULT:
        if k in hp and hp[k] == v:
            hp.pop(k)
    if not hp.get("safety"):
        for k in SAFETY_FIELDS:
            if k not in keep:
                hp.pop(k, None)
    return hp


def fingerprint(env, episodes: int, hyper=None) -> str:
    """12 hex digits of what decides an evaluation's per-episode results apart from the method (see
    the module): the environment, the episode count and the user's settings (``hyper``'s fields
    that differ from ``Hyper()``'s; the method's own values are in ``method_digest``)."""
    from sncore.config import Hyper

    h = hashlib.sha256()
    cfg = dataclasses.asdict(env.cfg)
    from envs.config import NoisyObsConfig

    defaults = {"default": dataclasses.asdict(NoisyObsConfig())}
    for group, name, off in ADDED_AT_DEFAULT:  # so that committed points keep their names
        d = cfg if group is None else cfg[group]
        if d.get(name, off) == defaults.get(off, off):
            d.pop(name, None)
    h.update(json.dumps(cfg, sort_keys=True, default=str).encode())
    if env.fixed_heights is not None:
        h.update(np.asarray(env.fixed_heights).tobytes())
    h.update(str(episodes).encode())
    if hyper is not None:
        dflt, mine = hyper_json(Hyper()), hyper_json(hyper)
        over = {k: v for k, v in mine.items() if v != dflt[k]}
        if over:  # (nothing is added without settings)
            h.update(json.dumps(over, sort_keys=True, default=str).encode())
    return h.hexdigest()[:12]


def params_digest(name: str, params) -> str:
    """For a PPO method, ``-`` and 8 hex digits of the bytes of the params it will load (given in
    ``params`` {method: folder} or shipped); "" for every other method."""
    from envs.baselines.ppo import default_path
    from experiments.methods import PPO_METHODS

    if name not in PPO_METHODS:
        return ""
    path = (params or {}).get(name) or default_path(name == "ppo_proximity")
    h = hashlib.sha256()
    for f in ("config.json", "params.npz"):
        h.update(pathlib.Path(path, f).read_bytes())
    return "-" + h.hexdigest()[:8]


def method_digest(env, name: str, hyper, params=None) -> str:
    """What a method's point adds to the run's fingerprint: for a SocialNav-Map variant, ``-`` and
    8 hex digits of the Hyper and PolicyConfig it resolves to (so a point is never read for a
    method whose definition or defaults changed since it was written); for a PPO method its
    params' digest; "" for the other baselines (their settings are the env's)."""
    from experiments.methods import METHODS, method_hyper, policy_config

    if METHODS.get(name) != "socialnav_map":
        return params_digest(name, params)
    doc = {"hyper": hyper_json(method_hyper(name, hyper)),
           "shapes": dataclasses.asdict(policy_config(env, name))}
    safety_on = doc["hyper"]["safety"]
    drop_inert_hyper(doc["hyper"])  # fields added later: no effect at these values
    if not safety_on:
        doc["shapes"].pop("robot_forward_m", None)
    return "-" + hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:8]


def point_path(folder, method: str, seed: int, fp: str) -> pathlib.Path:
    """Where (method, seed) of a run with fingerprint ``fp`` lands in ``folder``."""
    return pathlib.Path(folder) / f"{method.replace('/', '_')}-seed{seed}-{fp}.npz"


def save_point(path, out: dict) -> None:
    """Write a finished (method, seed): its per-episode metrics and the episodes' ``ok`` and
    ``redraws`` (a ``run_episodes`` result)."""
    write_npz(path, **{f"m_{k}": np.asarray(v) for k, v in out["metrics"].items()},
              **{f"r_{k}": np.asarray(out[k]) for k in ("ok", "redraws")})


def load_point(path, episodes: int):
    """A point written by ``save_point``, or None when the file does not load (truncated by a
    kill, another layout or episode count): it is named on stderr and recomputed."""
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
