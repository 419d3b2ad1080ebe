"""``snmap verify``: do a results folder's points still hold under today's code?

For each point of ``FOLDER/points`` the run that made it is rebuilt (from the run record the
point carries, or, for a point written before points carried one, from the folder's
results.json and the point's name, whose fingerprint and method digest must match), its first
``--episodes`` episodes are computed again with today's code, and every per-episode value is
compared bit for bit with the point's (``--rtol``: within a relative tolerance). A point is

- ``current``: it carries today's code stamp and its episodes recompute equal;
- ``equal``: no stamp or another one, but its episodes recompute equal (``--stamp`` then writes
  today's stamp into it, with how many episodes were checked, so that runs load it again);
- ``differs``: some recomputed episode differs (the point stays as it is; a run recomputes it);
- ``unknown``: its run cannot be rebuilt (the reason is given).

Exits 1 when a point differs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import re

import numpy as np

from envs.config import EnvConfig
from experiments.methods import METHODS, resolve
from experiments.points import code_stamp, episode_keys, fingerprint, read_point, save_point, stamp_changes
from experiments.progress import Progress
from experiments.results import REMOVED_FIELDS
from experiments.run import EnvSpec, MethodSpec
from sncore.fields import check_range

__all__ = ["point_run", "verify_folder"]

NAME = re.compile(r"^(?P<m>.+)-seed(?P<s>\d+)-(?P<fp>[0-9a-f]{12})(?P<pool>L[a-z]+)?(?P<dg>-[0-9a-f]{8})?\.npz$")


class Unknown(Exception):
    """The run that made a point cannot be rebuilt."""



def _env_of_config(config: dict, map_path):
    from envs.env import SocialNavEnv  # (brax: imported when a folder is verified, not for --help)
    from envs.floorplan import load_map_file

    try:
        cfg = EnvConfig.from_dict(config, REMOVED_FIELDS)
        heights = load_map_file(map_path, cfg.scene.resolution_m) if map_path else None
        return SocialNavEnv(cfg, heights=heights)
    except (KeyError, TypeError, ValueError, OSError) as e:
        raise Unknown(f"the recorded configuration does not build ({e.__class__.__name__}: {e})") from None


def point_run(path) -> tuple:
    """(env, Method, seed, episodes, pool, record) of the run that made the point at ``path``
    (raises ``Unknown`` with the reason when it cannot be rebuilt). A point without a run record
    is matched with its folder's results.json: the fingerprint and the method digest in its name
    must be those of the configuration and a method of today's."""
    path = pathlib.Path(path)
    out, _, record = read_point(path)
    episodes = len(out["metrics"]["SR"])
    if record is not None:
        if "env" in record:
            env = EnvSpec.from_json(record["env"]).build()
        else:
            env = _env_of_config(record["env_config"], record.get("map"))
        spec = MethodSpec.from_json(record["method"])
        m = resolve(spec.name, spec.settings_dict, spec.params)
        return env, m, int(record["seed"]), int(record["episodes"]), record.get("pool", "serial"), record
    g = NAME.match(path.name)
    if g is None:
        raise Unknown("not a point's name")
    res = path.parent.parent / "results.json"
    if not res.is_file():
        raise Unknown("no run record, and no results.json beside it")
    scen = json.loads(res.read_text()).get("scenario") or {}
    env = _env_of_config(scen.get("config") or {}, scen.get("map"))
    if fingerprint(env, episodes) != g["fp"]:
        raise Unknown("its folder's results.json describes another environment than its name")
    digest = g["dg"] or ""
    for name in [n for n in METHODS if n.replace("/", "_") == g["m"]]:
        m = resolve(name)
        if m.digest(env) == digest:
            config = json.loads(json.dumps(dataclasses.asdict(env.cfg), default=str))
            pool = "lockstep" if g["pool"] else "serial"
            record = {"env_config": config, "map": scen.get("map"), "method": {"name": name}, "seed": int(g["s"]),
                      "episodes": episodes, "pool": pool}
            return env, m, int(g["s"]), episodes, pool, record
    raise Unknown(f"no method of today's named {g['m']!r} has the digest {digest or '(none)'} of its name")


def _differences(a: dict, b: dict, n: int, rtol: float = 0.0) -> list:
    """The per-episode columns that differ between two results' first ``n`` episodes: bit for bit,
    or by more than ``rtol`` relative (a value and its recomputation on another machine's CPU)."""
    cols = sorted(set(a["metrics"]) & set(b["metrics"]))

    def same(x, y):
        x, y = np.asarray(x, np.float64)[:n], np.asarray(y, np.float64)[:n]
        return np.array_equal(x, y, equal_nan=True) if rtol == 0 else np.allclose(x, y, rtol=rtol, atol=0, equal_nan=True)

    bad = [k for k in cols if not same(a["metrics"][k], b["metrics"][k])]
    bad += [k for k in ("ok", "redraws") if not np.array_equal(np.asarray(a[k])[:n], np.asarray(b[k])[:n])]
    return bad


def verify_folder(folder, episodes: int = 16, stamp: bool = False, batch: int = 16, rtol: float = 0.0) -> list:
    """One row per point of ``folder/points``: {point, method, seed, status, detail,
    stamp_current (whether its stamp names today's code)} (see the module); with ``stamp``,
    points whose episodes recompute equal (bit for bit: a stamp is never written under ``rtol``)
    get today's code stamp."""
    from envs.rollout import run_episodes

    if stamp and rtol:
        raise ValueError("--stamp needs bit-for-bit equality: drop --rtol")
    rows = []
    files = sorted(f for f in (pathlib.Path(folder) / "points").glob("*.npz") if not f.name.endswith(".tmp.npz"))
    with Progress(len(files), f"verify {folder}", unit="point") as bar:
        for f in files:
            row = {"point": str(f), "method": None, "seed": None}
            try:
                env, m, seed, total, pool, record = point_run(f)
            except Unknown as e:
                rows.append({**row, "status": "unknown", "detail": str(e)})
                bar.update()
                continue
            except ValueError as e:
                rows.append({**row, "status": "unknown", "detail": f"its run does not build today ({e})"})
                bar.update()
                continue
            row.update(method=m.name, seed=seed)
            out, old, _ = read_point(f)
            n = min(episodes, total)
            fresh = run_episodes(env, m.build(env), episode_keys(seed, total)[:n], slots=min(n, batch), pool=pool)
            bad = _differences(fresh, out, n, rtol)
            code = code_stamp(m.code())
            changed = stamp_changes(old, code)
            row["stamp_current"] = not changed
            if bad:
                rows.append({**row, "status": "differs", "detail": f"first {n} episodes: {', '.join(bad)} differ"
                             + (" (its stamp names today's code)" if not changed else f" ({changed})")})
            elif not changed:
                rows.append({**row, "status": "current", "detail": f"first {n} episodes equal"})
            else:
                if stamp:
                    save_point(f, out, {**code, "verified": n}, record)
                rows.append({**row, "status": "equal", "detail": f"first {n} episodes equal; "
                             + ("stamped with today's code" if stamp else f"not stamped ({changed})")})
            bar.update()
    return rows


def run(args) -> int:
    check_range("--episodes", args.episodes, 1, 100000)
    check_range("--batch", args.batch, 1, 4096)
    check_range("--rtol", args.rtol, 0.0, 1.0)
    differs = False
    for folder in args.folders:
        if not (pathlib.Path(folder) / "points").is_dir():
            raise ValueError(f"{folder}: no points/ folder (a folder written by snmap evaluate, ablation or sweep)")
        rows = verify_folder(folder, args.episodes, args.stamp, args.batch, args.rtol)
        print(f"\n{folder}: " + ", ".join(f"{sum(r['status'] == s for r in rows)} {s}"
                                         for s in ("current", "equal", "differs", "unknown")))
        print("| point | status | detail |\n|---|---|---|")
        for r in rows:
            print(f"| {pathlib.Path(r['point']).name} | {r['status']} | {r['detail']} |")
        differs |= any(r["status"] == "differs" for r in rows)
    return 1 if differs else 0


def add_parser(sub):
    p = sub.add_parser("verify", help="recompute a results folder's first episodes and compare them with its points",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", nargs="+", metavar="FOLDER", help="results folders (each with a points/ folder)")
    p.add_argument("--episodes", type=int, default=16, help="episodes of each point to compute again")
    p.add_argument("--batch", type=int, default=16, help="episodes in flight at once")
    p.add_argument("--rtol", type=float, default=0.0,
                   help="compare within this relative tolerance instead of bit for bit (another machine's CPU "
                        "may round the last bits otherwise)")
    p.add_argument("--stamp", action="store_true",
                   help="write today's code stamp into the points whose episodes recompute equal")
    p.set_defaults(func=run)
