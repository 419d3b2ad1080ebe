"""The method registry: every name ``snmap`` accepts for ``--methods``, and how to build it.

Baselines come from ``envs.baselines.REGISTRY``; SocialNav-Map and its variants
(``sncore.policy.VARIANTS``) are adapted here, above both layers.
"""

from __future__ import annotations

__all__ = ["PPO_METHODS", "method_registry", "parse_params", "socialnav_map"]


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


def socialnav_map(static, hyper=None, variant: str = "socialnav_map"):
    """SocialNav-Map (``sncore.policy``) as a simulator policy; params = its SNMConfig."""
    from envs.baselines import Policy, static_fn
    from sncore import policy as snm

    cfg = snm.make_config(static, method_hyper(variant, hyper), variant)

    def init(params, obs, sim):
        return snm.init(params, obs)

    def act(params, pstate, obs, sim):
        pstate, action, _ = snm.act(params, pstate, obs)
        return pstate, action

    return Policy(static_fn(init), static_fn(act), cfg)


def _policy_static(env, variant: str = "socialnav_map"):
    from sncore import policy as snm
    from sncore.config import PolicyConfig

    return PolicyConfig.for_env(env.cfg, **snm.variant_static(variant))


PPO_METHODS = ("ppo", "ppo_proximity")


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


def method_registry(params: dict | None = None):
    """Name -> factory(env, hyper=None) -> Policy. ``params``: {PPO method: params folder}
    (default: the shipped params)."""
    from envs import baselines
    from sncore.policy import VARIANTS

    params = params or {}

    def baseline(n):
        return lambda env, hyper=None: baselines.make(n, env, **({"path": params[n]} if n in params else {}))

    reg = {name: baseline(name) for name in baselines.REGISTRY}
    for name in VARIANTS:
        reg[name] = (lambda v: lambda env, hyper=None: socialnav_map(_policy_static(env, v), hyper, v))(name)
    return reg
