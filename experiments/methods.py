"""The methods layer: every name ``snmap`` accepts for ``--methods``, and how to build it.

One registry (``METHODS``): the baselines (``envs.baselines``, each module's factory) and
SocialNav-Map with its variants (``sncore.policy.VARIANTS``, adapted here to the policy protocol of
``envs.policy``: this module sits above both the method and the simulator). ``method_registry``
turns it into {name: factory(env, hyper=None) -> Policy}.
"""

from __future__ import annotations

import importlib

__all__ = ["BASELINES", "METHODS", "PPO_METHODS", "method_hyper", "method_registry", "parse_params",
           "policy_config", "socialnav_map"]

# baseline name -> "module:factory" under envs.baselines (factory(env, **kw) -> Policy)
BASELINES = {
    "astar": "astar:make",
    "orca": "orca:make",
    "orca_falcon": "orca_falcon:make",
    "ppo": "ppo:make",
    "ppo_proximity": "ppo:make_proximity",
}
PPO_METHODS = ("ppo", "ppo_proximity")


def _snm_names():
    from sncore.policy import VARIANTS

    return list(VARIANTS)


# every method: name -> "baseline" or "socialnav_map" (the family its factory comes from)
METHODS = {**{n: "baseline" for n in BASELINES}, **{n: "socialnav_map" for n in _snm_names()}}


def method_hyper(variant: str, hyper=None):
    """The Hyper a SocialNav-Map variant runs with. ``hyper``: a mapping of exact settings, or a
    Hyper (``--set`` applied to the defaults: its fields that differ from the defaults are the
    user's settings), or None; the variant's full method supplies the other values."""
    import dataclasses
    from collections.abc import Mapping

    from sncore import policy as snm
    from sncore.config import Hyper

    if hyper is None:
        over = {}
    elif isinstance(hyper, Mapping):
        over = dict(hyper)
    else:
        dflt = Hyper()
        over = {f.name: getattr(hyper, f.name) for f in dataclasses.fields(Hyper)
                if getattr(hyper, f.name) != getattr(dflt, f.name)}
    return snm.variant_hyper(variant, over)


def policy_config(env, variant: str = "socialnav_map"):
    """SocialNav-Map's static configuration (map, window, rings) for ``env`` and ``variant``;
    refuses a scene larger than the policy's map in one line."""
    from sncore import policy as snm
    from sncore.config import PolicyConfig

    return PolicyConfig.for_env(env.cfg, **snm.variant_shapes(variant))


def socialnav_map(shapes, hyper=None, variant: str = "socialnav_map"):
    """SocialNav-Map (``sncore.policy``) as a simulator policy; params = its SNMConfig. Its
    ``explain`` returns the drawables of ``envs.policy.DRAWABLES``."""
    import jax
    import jax.numpy as jnp

    from envs.policy import Policy, static_fn
    from sncore import policy as snm
    from sncore.coords import map_to_world

    cfg = snm.make_config(shapes, method_hyper(variant, hyper), variant)

    def init(params, obs, sim):
        return snm.init(params, obs)

    def act(params, pstate, obs, sim):
        pstate, action, _ = snm.act(params, pstate, obs)
        return pstate, action

    def explain(params, pstate, obs, sim):
        pstate, action, info = snm.act(params, pstate, obs)
        c = params.shapes
        W = c.window_cells
        r0, c0 = info["window_origin"][0], info["window_origin"][1]
        win = lambda a: jax.lax.dynamic_slice(a, (r0, c0), (W, W))  # noqa: E731
        off = jnp.stack([c0, r0]).astype(jnp.float32)
        to_world = lambda cells: map_to_world(cells.astype(jnp.float32) + off, pstate.start, c)  # noqa: E731
        # remaining life of each dynamic cell: 1 for a disk stamped this step, down to 1 / (T + 1)
        life = jnp.clip(win(pstate.expire) - (pstate.t - 1) + 1, 0, None) / (params.hyper.t_decay + 1.0)
        jj, ii = jnp.meshgrid(jnp.arange(W), jnp.arange(W))
        return pstate, action, {
            "path": to_world(info["path"]), "short_term_goal": to_world(info["stg"]),
            "goal": to_world(info["goal_window"]),
            "predictions": {"history": info["pred_history"], "orientation": info["pred_orientation"],
                            "fused": info["pred_fused"]},
            "map_obstacles": win(pstate.static_map) | win(pstate.marks), "map_dynamic": life,
            "map_field": info["field"], "map_cells_xy": to_world(jnp.stack([jj, ii], -1))}

    return Policy(static_fn(init), static_fn(act), cfg, explain=static_fn(explain))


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


def _baseline_factory(name: str, path=None):
    module, _, factory = BASELINES[name].partition(":")

    def build(env, hyper=None):  # imported on use: ppo pulls in brax
        make = getattr(importlib.import_module(f"envs.baselines.{module}"), factory)
        return make(env, **({"path": path} if path else {}))

    return build


def method_registry(params: dict | None = None):
    """Name -> factory(env, hyper=None) -> Policy for every name in ``METHODS``. ``params``:
    {PPO method: params folder} (default: the shipped params)."""
    params = params or {}
    reg = {}
    for name, family in METHODS.items():
        if family == "baseline":
            reg[name] = _baseline_factory(name, params.get(name))
        else:
            reg[name] = (lambda v: lambda env, hyper=None: socialnav_map(policy_config(env, v), hyper, v))(name)
    return reg
