"""The method registry: every name ``snmap`` accepts for ``--methods``, and how to build it.

Baselines come from ``envs.baselines.REGISTRY``; SocialNav-Map and its variants
(``sncore.policy.VARIANTS``) are adapted here, above both layers.
"""

from __future__ import annotations

__all__ = ["method_registry", "socialnav_map"]


def socialnav_map(static, hyper=None, variant: str = "socialnav_map"):
    """SocialNav-Map (``sncore.policy``) as a simulator policy; params = its SNMConfig."""
    from envs.baselines import Policy, static_fn
    from sncore import policy as snm

    cfg = snm.make_config(static, hyper, variant)

    def init(params, obs, sim):
        return snm.init(params, obs)

    def act(params, pstate, obs, sim):
        pstate, action, _ = snm.act(params, pstate, obs)
        return pstate, action

    return Policy(static_fn(init), static_fn(act), cfg)


def _policy_static(env):
    from sncore.config import PolicyConfig

    return PolicyConfig.for_env(env.cfg)


def method_registry():
    """Name -> factory(env, hyper=None) -> Policy."""
    from envs import baselines
    from sncore.policy import VARIANTS

    reg = {name: (lambda n: lambda env, hyper=None: baselines.make(n, env))(name) for name in baselines.REGISTRY}
    for name in VARIANTS:
        reg[name] = (lambda v: lambda env, hyper=None: socialnav_map(_policy_static(env), hyper, v))(name)
    return reg
