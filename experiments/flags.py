"""The flags shared by the commands that build an environment and run episodes on it, and the
environment they describe.

``add_common`` adds them to a subcommand, ``check_common`` validates the run-size flags and
``build_env`` turns them into a ``SocialNavEnv`` (preset, scenario or map file, humans, ``--env``
overrides). The library's errors name config fields; this module names the flags.
"""

from __future__ import annotations

import dataclasses

__all__ = ["FIELD_FLAGS", "add_common", "as_flag", "build_env", "check_common", "check_map_has_episodes"]


# the library's errors name config fields; the commands name the flags that set them
FIELD_FLAGS = {"scene.scenario": "--scenario", "preset": "--preset"}


def as_flag(message: str) -> str:
    """A library error about a field that a flag sets, reworded to name the flag."""
    for field, flag in FIELD_FLAGS.items():
        if message.startswith(field + " "):
            return flag + message[len(field):]
    return message


# --humans-model -> humans.avoidance ("" keeps the preset's: the released waypoint walkers)
HUMAN_MODELS = {"walkers": "", "social_force": "social_force", "sfm": "social_force", "orca": "orca"}


def build_env(args):
    """The environment of ``args`` (``add_common``'s flags); a bad flag fails in one line naming it."""
    from envs.config import apply_overrides, preset, scenario_config
    from envs.env import SocialNavEnv
    from envs.floorplan import load_map_file
    from experiments.methods import policy_config

    try:
        cfg = preset(getattr(args, "preset", None) or "socialnav_map", scenario=args.scenario)
    except ValueError as e:
        raise ValueError(as_flag(str(e))) from None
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
    model = getattr(args, "humans_model", None)
    if model is not None:
        if model not in HUMAN_MODELS:
            raise ValueError(f"--humans-model must be one of {list(HUMAN_MODELS)}; got {model!r}")
        if HUMAN_MODELS[model]:
            hum = dataclasses.replace(hum, avoidance=HUMAN_MODELS[model])
    cfg = dataclasses.replace(cfg, humans=hum, humans_in_view_only=getattr(args, "humans_in_view", False))
    observe = getattr(args, "observe", None)
    if observe is not None:
        from envs.config import OBSERVE

        if observe not in OBSERVE:
            raise ValueError(f"--observe must be one of {list(OBSERVE)}; got {observe!r}")
        cfg = dataclasses.replace(cfg, observe=observe)
    try:
        cfg = apply_overrides(cfg, getattr(args, "env", None))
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
        check_map_has_episodes(env)
    return env


def check_map_has_episodes(env):
    """Refuse a fixed map on which no start/goal pair can be drawn (one line naming --map)."""
    import jax

    from envs.episode import sample_episode

    ep = jax.jit(lambda k: sample_episode(k, env.fixed_heights, env.cfg, env.res))(jax.random.PRNGKey(0))
    if not bool(ep.ok):
        raise ValueError("--map: no reachable start/goal pair with the robot's footprint clear "
                         f"at geodesic distance in [{env.cfg.scene.geodesic_min_m}, "
                         f"{env.cfg.scene.geodesic_max_m}] m")


def check_common(args, methods):
    """Validate the run-size flags (one line naming the flag)."""
    if not 1 <= args.episodes <= 1_000_000:
        raise ValueError(f"--episodes must be in [1, 1000000]; got {args.episodes}")
    if not 1 <= args.seeds <= 100:
        raise ValueError(f"--seeds must be in [1, 100]; got {args.seeds}")
    if not 1 <= args.batch <= 4096:
        raise ValueError(f"--batch must be in [1, 4096]; got {args.batch}")
    pool = getattr(args, "pool", None)
    if pool is not None and pool not in ("serial", "lockstep"):
        raise ValueError(f"--pool must be serial or lockstep; got {pool!r}")
    if getattr(args, "paired_with", None) and args.paired_with not in methods:
        raise ValueError(f"--paired-with must be one of --methods {methods}; got {args.paired_with!r}")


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
                   help="observe only humans in the camera's view, in range and unoccluded (default: all, as the paper)")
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
                   help="SocialNav-Map hyperparameter, e.g. --set r_human=0.3 --set alpha=0.7")


def pool_of(args) -> str:
    """The episode pool a run uses: --pool, else the backend's default."""
    from envs.rollout import default_pool

    return getattr(args, "pool", None) or default_pool()


def pool_suffix(args) -> str:
    """What a lockstep run adds to its points' fingerprint: its results can differ from the serial
    pool's in the last bits (vectorised cos/sin) and between backends, so their points never mix."""
    import jax

    return "" if pool_of(args) == "serial" else f"L{jax.default_backend()}"
