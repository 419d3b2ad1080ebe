"""The run layer: a run is a frozen value, and ``evaluate_run(run)`` evaluates it.

A ``Run`` says everything that decides an evaluation's numbers and where they go: the
environment (``EnvSpec``: preset, scenario or map, humans, observation tier, ``--env`` fields),
the methods (``MethodSpec``: a name, the user's exact settings, a PPO params folder), the
episodes and seeds, the batch and pool, the output folder, the method the others are paired
with. Every command turns its flags into run values and hands them here; so does the Python API:

    from experiments.run import Run, evaluate_run
    res = evaluate_run(Run(methods=("astar", "socialnav_map"), episodes=8, batch=8))
    res.per["socialnav_map"]["SR"]  # per-episode results, episode i of seed s = fold_in(PRNGKey(s), i)

With an output folder, each finished (method, seed) is written there as a point the moment it
lands and loaded by a rerun, unless other code computed it (``experiments.points``); the folder
gets ``run.json`` (this run: ``snmap evaluate --run FILE`` runs it again), ``results.json``,
``results.md``, ``table.md``, ``table.tex`` and ``episodes.csv`` (``experiments.results``).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import pathlib
from typing import TYPE_CHECKING

import jax

from envs.config import OBSERVE, PRESETS, apply_overrides, preset, scenario_config
from envs.rollout import default_pool, run_episodes
from experiments import results as R
from experiments.files import OutLock, write_json
from experiments.hosts import agree
from experiments.methods import policy_config, resolve
from experiments.points import code_stamp, episode_keys, fingerprint, load_point, point_path, save_point
from experiments.progress import Progress
from sncore.fields import check_range, split_assignment
from sncore.variants import config

if TYPE_CHECKING:
    from experiments.results import Results

__all__ = ["EnvSpec", "HUMAN_MODELS", "MethodSpec", "Run", "evaluate_run", "finished", "pool_suffix", "run_methods"]

# --humans-model -> humans.avoidance ("" keeps the preset's: the released waypoint walkers)
HUMAN_MODELS = {"walkers": "", "social_force": "social_force", "sfm": "social_force", "orca": "orca"}
POOLS = ("serial", "lockstep")


def _fields_of(cls, doc: dict, what: str) -> dict:
    """``doc`` (a run file's object) checked against ``cls``'s fields: one line naming an unknown one."""
    known = {f.name for f in dataclasses.fields(cls)}
    bad = sorted(set(doc) - known)
    if bad:
        raise ValueError(f"run file: unknown {what}field {bad[0]!r}; allowed: {sorted(known)}")
    return dict(doc)


def _frozen_settings(settings) -> tuple:
    if isinstance(settings, tuple):
        settings = dict(settings)
    return tuple(sorted(dict(settings or {}).items()))


@dataclasses.dataclass(frozen=True)
class EnvSpec:
    """The environment of a run, as the flags of ``snmap evaluate`` give it (each field is the
    flag of the same name): a ``preset`` on a ``scenario`` (or a floor plan ``map`` at
    ``map_resolution`` m per cell), ``humans`` per episode (None: by free area), ``humans_react``,
    ``humans_model`` (walkers, social_force or sfm, orca; None: the preset's), ``observe``
    (oracle, fov, noisy; None: the preset's) and ``env`` (``FIELD=VALUE`` simulator settings,
    applied in order last)."""
    preset: str = "socialnav_map"
    scenario: str = "apartments"
    map: str | None = None
    map_resolution: float = 0.05
    humans: int | None = None
    humans_react: bool = False
    humans_model: str | None = None
    observe: str | None = None
    env: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "env", tuple(self.env))
        if self.preset not in PRESETS:
            raise ValueError(f"--preset must be one of {sorted(PRESETS)}; got {self.preset!r}")
        if self.humans is not None:
            check_range("--humans", self.humans, 0, 16)
        check_range("--map-resolution", self.map_resolution, 0.01, 0.5)
        if self.humans_model is not None and self.humans_model not in HUMAN_MODELS:
            raise ValueError(f"--humans-model must be one of {list(HUMAN_MODELS)}; got {self.humans_model!r}")
        if self.observe is not None and self.observe not in OBSERVE:
            raise ValueError(f"--observe must be one of {list(OBSERVE)}; got {self.observe!r}")
        for item in self.env:
            split_assignment(item, "--env", "FIELD=VALUE")

    def build(self):
        """The ``SocialNavEnv`` (one per spec in a process); a bad field fails in one line naming it."""
        return _build_env(self)

    def to_json(self) -> dict:
        return {**dataclasses.asdict(self), "env": list(self.env)}

    @classmethod
    def from_json(cls, doc: dict) -> "EnvSpec":
        return cls(**_fields_of(cls, doc, "env "))


@functools.lru_cache(maxsize=16)
def _build_env(spec: EnvSpec):
    from envs.env import SocialNavEnv  # (brax: imported when an environment is built, not for --help)
    from envs.floorplan import load_map_file

    try:
        cfg = preset(spec.preset, scenario=spec.scenario)
    except ValueError as e:
        msg = str(e)
        raise ValueError("--scenario" + msg[len("scene.scenario"):] if msg.startswith("scene.scenario") else msg) from None
    heights = None
    if spec.map:
        heights = load_map_file(spec.map, spec.map_resolution)
        scene = scenario_config(spec.scenario, resolution_m=spec.map_resolution,
                                size_m=max(heights.shape) * spec.map_resolution)
        cfg = dataclasses.replace(cfg, scene=scene)
    hum = cfg.humans
    if cfg.scene.scenario == "ethucy":  # replayed crowds: as many of the recording's pedestrians as fit
        hum = dataclasses.replace(hum, max_humans=16 if spec.humans is None else max(spec.humans, 1), min_humans=0)
    elif spec.humans is not None:
        hum = dataclasses.replace(hum, fixed_count=spec.humans, max_humans=max(spec.humans, 1), min_humans=0)
    if spec.humans_react:
        hum = dataclasses.replace(hum, react_to_robot=True)
    if spec.humans_model is not None and HUMAN_MODELS[spec.humans_model]:
        hum = dataclasses.replace(hum, avoidance=HUMAN_MODELS[spec.humans_model])
    cfg = dataclasses.replace(cfg, humans=hum)
    if spec.observe is not None:
        cfg = dataclasses.replace(cfg, observe=spec.observe)
    try:
        cfg = apply_overrides(cfg, spec.env)
    except ValueError as e:
        raise ValueError(f"--env: {e}") from None
    if heights is not None and cfg.scene.scenario == "ethucy":
        raise ValueError("--map cannot be combined with --scenario ethucy:DIR (the area comes from the tracks)")
    env = SocialNavEnv(cfg, heights=heights)
    if heights is not None:

        try:
            policy_config(env)  # the policy's map must hold the scene
        except ValueError as e:
            raise ValueError(f"--map: {e}") from None
        _check_map_has_episodes(env)
    return env


def _check_map_has_episodes(env):
    """Refuse a fixed map on which no start/goal pair can be drawn (one line naming --map)."""
    import jax

    from envs.episode import sample_episode

    ep = jax.jit(lambda k: sample_episode(k, env.fixed_heights, env.cfg, env.res))(jax.random.PRNGKey(0))
    if not bool(ep.ok):
        raise ValueError("--map: no reachable start/goal pair with the robot's footprint clear "
                         f"at geodesic distance in [{env.cfg.scene.geodesic_min_m}, "
                         f"{env.cfg.scene.geodesic_max_m}] m")


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One method of a run: ``name`` (a registered method or ``package.module:factory``), the
    user's exact ``settings`` ({field: value}: each reaches the method as given), a PPO method's
    ``params`` folder (None: the shipped ones) and the ``label`` its results go under (default:
    the name; two specs of one method with other settings need their own labels)."""
    name: str
    settings: tuple = ()
    params: str | None = None
    label: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "settings", _frozen_settings(self.settings))
        if not self.name:
            raise ValueError("--methods: empty method name")
        if self.label is None:
            object.__setattr__(self, "label", self.name)

    @property
    def settings_dict(self) -> dict:
        return dict(self.settings)

    def resolve(self):
        """``experiments.methods.Method`` of this spec (one-line errors)."""
        return resolve(self.name, self.settings_dict, self.params)

    def to_json(self) -> dict:
        d = {"name": self.name}
        if self.settings:
            d["settings"] = self.settings_dict
        if self.params is not None:
            d["params"] = self.params
        if self.label != self.name:
            d["label"] = self.label
        return d

    @classmethod
    def from_json(cls, doc) -> "MethodSpec":
        if isinstance(doc, str):
            return cls(doc)
        doc = _fields_of(cls, doc, "method ")
        return cls(doc["name"], doc.get("settings") or {}, doc.get("params"), doc.get("label"))


@dataclasses.dataclass(frozen=True)
class Run:
    """An evaluation: ``methods`` (MethodSpec, or plain names) on ``episodes`` episodes of each
    seed in ``seeds`` of ``env``; ``batch`` episodes in flight at once, the ``pool`` layout
    (None: the backend's default); results in ``out`` (None: nothing written, no points);
    ``paired_with``: the label every other method is also reported against, episode by episode;
    ``save_episodes``: also write each method's trajectories (not resumed from points);
    ``command``: the command it is made for (in captions)."""
    env: EnvSpec = EnvSpec()
    methods: tuple = ("astar",)
    episodes: int = 256
    seeds: tuple = (0,)
    batch: int = 32
    pool: str | None = None
    out: str | None = None
    paired_with: str | None = None
    save_episodes: bool = False
    command: str = "evaluate"

    def __post_init__(self):
        if isinstance(self.env, dict):
            object.__setattr__(self, "env", EnvSpec.from_json(self.env))
        ms = (self.methods,) if isinstance(self.methods, (str, MethodSpec)) else tuple(self.methods)
        ms = tuple(m if isinstance(m, MethodSpec) else MethodSpec.from_json(m) for m in ms)
        object.__setattr__(self, "methods", ms)
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if self.out is not None:
            object.__setattr__(self, "out", str(self.out))
        if not ms:
            raise ValueError("--methods must name at least one method")
        labels = [m.label for m in ms]
        dup = sorted({x for x in labels if labels.count(x) > 1})
        if dup:
            raise ValueError(f"--methods: {dup[0]!r} is listed twice (give each its own label)")
        check_range("--episodes", self.episodes, 1, 1_000_000)
        if not 1 <= len(self.seeds) <= 100:
            raise ValueError(f"--seeds must be in [1, 100]; got {len(self.seeds)}")
        for s in self.seeds:
            check_range("--seed", s, 0, 2**31 - 1)
        check_range("--batch", self.batch, 1, 4096)
        if self.pool is not None and self.pool not in POOLS:
            raise ValueError(f"--pool must be serial or lockstep; got {self.pool!r}")
        if self.paired_with is not None and self.paired_with not in labels:
            raise ValueError(f"--paired-with must be one of --methods {labels}; got {self.paired_with!r}")

    @property
    def labels(self) -> list:
        return [m.label for m in self.methods]

    def replace(self, **kw) -> "Run":
        return dataclasses.replace(self, **kw)

    def to_json(self) -> dict:
        return {"env": self.env.to_json(), "methods": [m.to_json() for m in self.methods],
                "episodes": self.episodes, "seeds": list(self.seeds), "batch": self.batch, "pool": self.pool,
                "out": self.out, "paired_with": self.paired_with, "save_episodes": self.save_episodes,
                "command": self.command}

    @classmethod
    def from_json(cls, doc: dict) -> "Run":
        return cls(**_fields_of(cls, doc, ""))

    @classmethod
    def read(cls, path) -> "Run":
        """The run a ``run.json`` holds (one-line errors naming the file)."""
        try:
            doc = json.loads(pathlib.Path(path).read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"--run {path}: not a readable run file ({e.__class__.__name__}: {e})") from None
        if not isinstance(doc, dict):
            raise ValueError(f"--run {path}: not a run file (a JSON object)")
        try:
            return cls.from_json(doc)
        except TypeError as e:
            raise ValueError(f"--run {path}: {e}") from None


def _pool_of(run: Run) -> str:
    return run.pool or default_pool()


def pool_suffix(run: Run) -> str:
    """What a lockstep run adds to its points' fingerprint: its results can differ from the serial
    pool's in the last bits (vectorised cos/sin) and between backends, so their points never mix."""
    return "" if _pool_of(run) == "serial" else f"L{jax.default_backend()}"


def run_methods(run: Run):
    """The run's methods resolved (``experiments.methods.Method``), each checked on its
    environment (settings in range, a PPO params folder that loads), before any episode runs."""
    env = run.env.build()
    out = []
    for spec in run.methods:
        m = spec.resolve()
        m.digest(env)  # a SocialNav-Map setting out of range fails here, naming the field
        if m.family == "socialnav_map":
            config(policy_config(env, m.name), m.name, m.settings)
        elif m.params is not None:
            m.build(env)  # a bad --params folder fails here
        out.append(m)
    return env, out


def _point_of(run, env, m, seed, fp):
    path = point_path(pathlib.Path(run.out) / "points", m.name, seed, fp + m.digest(env))
    record = {"env": run.env.to_json(), "method": MethodSpec(m.name, m.settings, m.params).to_json(), "seed": seed,
              "episodes": run.episodes, "pool": _pool_of(run)}
    return path, code_stamp(m.code()), record


def finished(run: Run) -> dict:
    """Without running anything: {label: {seed: point}} for the (method, seed) whose points in
    ``run.out`` are present and computed by today's code (the others are left out)."""
    env, methods = run_methods(run)
    fp = fingerprint(env, run.episodes) + pool_suffix(run)
    done = {}
    for spec, m in zip(run.methods, methods):
        for s in run.seeds:
            path, code, _ = _point_of(run, env, m, s, fp)
            out = load_point(path, run.episodes, code) if path.exists() else None
            if out is not None:
                done.setdefault(spec.label, {})[s] = out
    return done


def evaluate_run(run: Run, progress: str = "each", on_point=None, verbose: bool = True) -> "Results":
    """Evaluate ``run``: every method on the same episodes of every seed; per-episode results and
    summaries (``Results``). With ``run.out``: resumes from the finished points there and writes
    the results folder (see the module). ``progress``: "each" (a bar per method and seed),
    "total" (one bar for the run) or "none"; ``on_point(label, seed, out)`` is called as each
    (method, seed) finishes or loads; ``verbose`` prints what loads and the tables."""
    env, methods = run_methods(run)
    folder = pathlib.Path(run.out) if run.out is not None else None
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        OutLock.take(folder)
        write_json(folder / "run.json", run.to_json())
    fp = fingerprint(env, run.episodes) + pool_suffix(run)
    pool = _pool_of(run)
    total = Progress(len(methods) * len(run.seeds) * run.episodes, run.command) if progress == "total" else None
    outs = {spec.label: {} for spec in run.methods}
    with total if total is not None else _Null():
        for s in run.seeds:
            keys = episode_keys(s, run.episodes)
            for k, (spec, m) in enumerate(zip(run.methods, methods)):
                first = (run.seeds.index(s) * len(methods) + k) * run.episodes
                path = None
                if folder is not None and not run.save_episodes:
                    path, code, record = _point_of(run, env, m, s, fp)
                    out = load_point(path, run.episodes, code) if path.exists() else None
                    if agree(int(out is not None), f"finished points ({path.name})"):
                        if verbose:
                            print(f"{spec.label} seed {s}: {run.episodes} episodes loaded from {path}")
                        outs[spec.label][s] = out
                        if total is not None:
                            total.set(first + run.episodes)
                        if on_point is not None:
                            on_point(spec.label, s, out)
                        continue
                policy = m.build(env)
                bar = Progress(run.episodes, f"{spec.label} seed {s}") if progress == "each" else _Null()
                with bar:
                    tick = bar.set if progress == "each" else (
                        (lambda n, f=first: total.set(f + n)) if total is not None else None)
                    out = run_episodes(env, policy, keys, slots=run.batch, record=run.save_episodes,
                                       on_progress=tick, pool=pool)
                outs[spec.label][s] = out
                if path is not None:
                    save_point(path, out, code, record)
                if run.save_episodes and folder is not None:
                    tag = f"-seed{s}" if len(run.seeds) > 1 else ""
                    R.save_trajectories(folder / f"episodes-{spec.label.replace('/', '_').replace(':', '_')}{tag}.npz",
                                        out, env)
                if on_point is not None:
                    on_point(spec.label, s, out)
    res = R.summarise_run(run, env, methods, outs)
    if folder is not None:
        R.write_folder(folder, res)
    if verbose:
        print(f"\n{R.caption(res)}\n")
        print(R.report(res))
    return res


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def set(self, n):
        pass
