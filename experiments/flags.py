"""The flags shared by the commands that build an environment and run episodes on it, turned
into run values (``experiments.run``).

``add_common`` adds them to a subcommand; ``env_spec`` and ``run_of`` turn them into an
``EnvSpec`` and a ``Run``; ``method_specs`` gives each method the ``--set`` values it takes.
"""

from __future__ import annotations

from experiments.methods import PPO_METHODS, resolve
from experiments.run import EnvSpec, MethodSpec, Run
from sncore.config import HYPER_FIELDS
from sncore.fields import check_range, split_assignment

__all__ = ["add_common", "build_env", "env_spec", "method_specs", "parse_params", "run_of", "set_values",
           "split_methods"]


def env_spec(args):
    """The ``experiments.run.EnvSpec`` of ``args`` (``add_common``'s flags; ``--humans-in-view``
    is ``--observe fov``)."""
    observe = getattr(args, "observe", None)
    if getattr(args, "humans_in_view", False):
        if observe not in (None, "fov"):
            raise ValueError(f"--humans-in-view is --observe fov; it cannot be combined with --observe {observe}")
        observe = "fov"
    return EnvSpec(preset=getattr(args, "preset", None) or "socialnav_map", scenario=args.scenario, map=args.map,
                   map_resolution=args.map_resolution, humans=args.humans,
                   humans_react=bool(getattr(args, "humans_react", False)),
                   humans_model=getattr(args, "humans_model", None), observe=observe,
                   env=tuple(getattr(args, "env", None) or ()))


def build_env(args):
    """The environment of ``args`` (``add_common``'s flags); a bad flag fails in one line naming it."""
    return env_spec(args).build()


def parse_params(values, methods) -> dict:
    """``--params`` values (``DIR`` for every PPO method listed, or ``METHOD=DIR``) -> {method: DIR}."""
    out = {}
    for v in values or []:
        name, sep, path = v.partition("=")
        targets = [name] if sep else [m for m in methods if m in PPO_METHODS]
        if not sep:
            path = v
        if sep and name not in PPO_METHODS:
            raise ValueError(f"--params METHOD=DIR: METHOD must be one of {list(PPO_METHODS)}; got {name!r}")
        if not targets:
            raise ValueError(f"--params {v!r}: no PPO method ({', '.join(PPO_METHODS)}) in --methods")
        for t in targets:
            out[t] = path
    return out


def set_values(items) -> dict:
    """``--set NAME=VALUE`` strings -> {name: value}: true/false as booleans, numbers as numbers,
    anything else as text (each method checks its own fields' kinds)."""
    out = {}
    for it in items or []:
        k, v = split_assignment(it, "--set")
        if v.lower() in ("true", "false"):
            out[k] = v.lower() == "true"
            continue
        try:
            f = float(v)
            out[k] = int(f) if f.is_integer() and "." not in v and "e" not in v.lower() else f
        except ValueError:
            out[k] = v
    return out


def method_specs(names, set_items=(), params=None, extra=None) -> tuple:
    """``MethodSpec`` of each of ``names`` with the ``--set`` values each takes: a value reaches
    every listed method that has a setting of that name (a SocialNav-Map variant: a ``Hyper``
    field; an own method: a parameter of its factory); one that no listed method takes is
    refused in one line. ``extra``: {name: settings} that a command adds (a sweep's axes)."""
    given = set_values(set_items)
    params = params or {}
    resolved = [resolve(n, None, params.get(n)) for n in names]
    for k in given:
        if not any(m.takes(k) for m in resolved):

            raise ValueError(f"--set {k}: no method in --methods ({', '.join(names)}) takes it"
                             + ("" if k in HYPER_FIELDS else f"; SocialNav-Map's settings: {sorted(HYPER_FIELDS)}"))
    out = []
    for n, m in zip(names, resolved):
        settings = {k: v for k, v in given.items() if m.takes(k)}
        settings.update((extra or {}).get(n, {}))
        resolve(n, settings, params.get(n))  # a setting the method's own switch sets fails here, by name
        out.append(MethodSpec(n, settings, params.get(n)))
    return tuple(out)


def split_methods(text: str) -> list:
    """``--methods`` text -> names (comma-separated; an own method's ``package.module:factory``
    is one name)."""
    names = [m.strip() for m in (text or "").split(",") if m.strip()]
    if not names:
        raise ValueError(f"--methods must list method names; got {text!r}")
    return names


def run_of(args, names, command: str, out=None, paired_with=None, extra=None):
    """The ``experiments.run.Run`` the shared flags of ``args`` describe for ``names``."""
    params = parse_params(getattr(args, "params", None), names)
    return Run(env=env_spec(args), methods=method_specs(names, getattr(args, "set", None), params, extra),
               episodes=args.episodes, seeds=tuple(args.seed + k for k in range(_seed_count(args.seeds))),
               batch=args.batch, pool=getattr(args, "pool", None), out=str(out if out is not None else args.out),
               paired_with=paired_with if paired_with is not None else getattr(args, "paired_with", None),
               save_episodes=bool(getattr(args, "save_episodes", False)), command=command)


def _seed_count(n: int) -> int:
    check_range("--seeds", n, 1, 100)
    return n


def add_common(p):
    """Add the shared flags to the argparse (sub)parser ``p``."""
    p.add_argument("--episodes", type=int, default=256, help="episodes per seed")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--seeds", type=int, default=1, help="independent episode sets: seed, seed+1, ...")
    p.add_argument("--preset", default="socialnav_map",
                   help="benchmark preset: socialnav_map, falcon (both on the released benchmark's rules), "
                        "falcon2024, fast_crowd, socialnav_map_blocking or falcon_blocking (README: Presets)")
    p.add_argument("--scenario", default="apartments",
                   help="apartments, buildings, or ethucy:DIR (the pedestrians of DIR's track file replayed "
                        "in an open area; e.g. ethucy:envs/data/ethucy/zara1)")
    p.add_argument("--map", default=None, help="floor plan file: PNG (dark = wall) or .npy bool (True = wall)")
    p.add_argument("--map-resolution", type=float, default=0.05, help="metres per cell of --map")
    p.add_argument("--humans", type=int, default=None, help="humans per episode (default: by free area, 2-6)")
    p.add_argument("--humans-react", action="store_true",
                   help="humans wait while the robot is close ahead (default: they ignore it, as in the paper)")
    p.add_argument("--humans-model", default=None,
                   help="walkers (the preset's waypoint walkers, default), social_force or sfm (Helbing and "
                        "Molnar's social force model) or orca (ORCA crowds, RVO2 as iGibson): in both the robot is an agent they see")
    p.add_argument("--observe", default=None,
                   help="what the robot observes of the humans: oracle (all, through walls: the paper; default), "
                        "fov (in view, in range, unoccluded) or noisy (a detector and tracker over fov: noise, "
                        "missed detections, tracks that end; --env obs_noise.FIELD=VALUE)")
    p.add_argument("--humans-in-view", action="store_true",
                   help="the same as --observe fov: only humans in the camera's view, in range and unoccluded")
    p.add_argument("--batch", type=int, default=32, help="episodes in flight at once (a finished one hands its slot to the next)")
    p.add_argument("--pool", default=None,
                   help="episode pool: serial (slots one after another: the fast layout on CPU) or lockstep "
                        "(all slots vmapped: for GPUs); default by backend (serial on CPU)")
    p.add_argument("--save-episodes", action="store_true", help="write DIR/episodes-<method>.npz")
    p.add_argument("--env", action="append", default=[], metavar="FIELD=VALUE",
                   help="simulator setting over the preset's, e.g. --env humans.avoidance=repel "
                        "--env robot.body_length_m=1.1 --env geodesic_metrics=true --env astar_tolerance_deg=15 "
                        "(docs: the benchmark's departures)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a setting of every listed method that has it, exact (SocialNav-Map's hyperparameters, an "
                        "own method's factory parameters), e.g. --set r_human=0.3 --set alpha=0.7")
