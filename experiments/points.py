"""Episode keys and the finished points of a run: what makes a run resumable and reproducible.

Episode ``i`` of a run with ``seed`` is a pure function of ``fold_in(PRNGKey(seed), i)``. A finished
(method, seed) is written as a *point* (``OUT/points/<method>-seed<s>-<fingerprint>.npz``) the moment
it lands; a rerun with the same arguments loads it instead of running it again. The fingerprint is
a digest of everything that decides the per-episode results (the environment's configuration and
map, the episode count; each method adds the digest of its settings,
``experiments.methods.Method.digest``), not the batch size: results do not depend on it.

A point also records the code that computed it (``code_stamp``: the simulator's and the method's
numerics versions, or an own method's source digest, and the backend) and the run that made it.
A point whose code differs from today's is never loaded: it is named on stderr and recomputed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
import sys
import zipfile

import numpy as np

from envs.config import MetricsConfig, NoisyObsConfig
from envs.metrics import SOCIAL
from experiments.files import write_npz
from experiments.stats import EXTRA, METRICS

__all__ = ["code_stamp", "drop_inert_hyper", "episode_keys", "fingerprint", "hyper_json", "load_point", "point_path",
           "read_point", "save_point", "stamp_changes"]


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
                    (None, "obs_noise", "default"), (None, "metrics", "default metrics")]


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


# Simulator fields removed since points were committed, with the value every committed point had:
# put back into the digest so that those points keep their names (field, that value).
REMOVED_AT = [("humans_in_view_only", False)]


def fingerprint(env, episodes: int) -> str:
    """12 hex digits of what decides an evaluation's per-episode results apart from the method (see
    the module): the environment's configuration and map, and the episode count."""
    h = hashlib.sha256()
    cfg = dataclasses.asdict(env.cfg)
    defaults = {"default": dataclasses.asdict(NoisyObsConfig()), "default metrics": dataclasses.asdict(MetricsConfig())}
    for group, name, off in ADDED_AT_DEFAULT:  # so that committed points keep their names
        d = cfg if group is None else cfg[group]
        if d.get(name, off) == defaults.get(off, off):
            d.pop(name, None)
    for name, value in REMOVED_AT:
        cfg[name] = value
    h.update(json.dumps(cfg, sort_keys=True, default=str).encode())
    if env.fixed_heights is not None:
        h.update(np.asarray(env.fixed_heights).tobytes())
    h.update(str(episodes).encode())
    return h.hexdigest()[:12]


def point_path(folder, method: str, seed: int, fp: str) -> pathlib.Path:
    """Where (method, seed) of a run with fingerprint ``fp`` lands in ``folder``."""
    return pathlib.Path(folder) / f"{method.replace('/', '_').replace(':', '_')}-seed{seed}-{fp}.npz"


def code_stamp(method_code: dict) -> dict:
    """The code a point is computed by: ``method_code`` (``experiments.methods.Method.code``:
    numerics versions or a source digest) and the JAX backend (another backend's compiler is
    another code path)."""
    import jax

    return {**method_code, "backend": jax.default_backend()}


def stamp_changes(old: dict | None, new: dict) -> str:
    """What differs between a point's code stamp and today's, in words ("" when nothing)."""
    if old is None:
        return "no code stamp (written before points recorded their code)"
    keys = [k for k in list(new) + [k for k in old if k not in new] if k != "verified"]
    diff = [f"{k} {old.get(k, '(none)')} -> {new.get(k, '(none)')}" for k in keys if old.get(k) != new.get(k)]
    return ", ".join(diff)


def save_point(path, out: dict, code: dict, record: dict | None = None) -> None:
    """Write a finished (method, seed): its per-episode metrics and the episodes' ``ok`` and
    ``redraws`` (a ``run_episodes`` result), the ``code`` stamp that computed it and the
    ``record`` of the run that made it (environment, method, seed, episodes), as JSON."""
    write_npz(path, **{f"m_{k}": np.asarray(v) for k, v in out["metrics"].items()},
              **{f"r_{k}": np.asarray(out[k]) for k in ("ok", "redraws")},
              c_code=np.str_(json.dumps(code, sort_keys=True)),
              **({"c_run": np.str_(json.dumps(record, sort_keys=True))} if record is not None else {}))


def read_point(path):
    """(result, code stamp or None, run record or None) of a point file; raises on a file that
    does not load."""
    with np.load(path) as z:
        out = {"metrics": {k[2:]: z[k] for k in z.files if k.startswith("m_")},
               **{k[2:]: z[k] for k in z.files if k.startswith("r_")}}
        code = json.loads(str(z["c_code"])) if "c_code" in z.files else None
        record = json.loads(str(z["c_run"])) if "c_run" in z.files else None
    return out, code, record


def load_point(path, episodes: int, code: dict):
    """A point written by ``save_point`` if it holds ``episodes`` episodes of every metric and was
    computed by the code ``code`` stamps; else None, with one line on stderr naming the file and
    why (truncated by a kill, another layout, other code): it is recomputed."""
    try:
        out, stamp, _ = read_point(path)
        missing = [k for k in METRICS + EXTRA + SOCIAL if k not in out["metrics"]] + sorted({"ok", "redraws"} - set(out))
        if missing:
            raise ValueError(f"no {missing[0]} (written before it was measured)" if missing[0] in SOCIAL
                             else f"no {missing[0]}")
        if any(len(v) != episodes for v in out["metrics"].values()):
            raise ValueError(f"not {episodes} episodes of every metric")
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        print(f"{path} does not load ({e.__class__.__name__}: {e}); it will be recomputed", file=sys.stderr)
        return None
    changed = stamp_changes(stamp, code)
    if changed:
        print(f"{path} was computed by other code ({changed}); it will be recomputed", file=sys.stderr)
        return None
    return out
