"""The methods layer: every name ``--methods`` accepts, resolved to a policy with exact settings.

Three families:
- the baselines (``envs.baselines``, one module's factory each; they take no settings; the PPO
  ones take a params folder);
- SocialNav-Map and its named variants (``sncore.variants``), adapted here to the policy protocol
  of ``envs.policy``; their settings are ``Hyper`` fields, exact (``sncore.variants.variant_hyper``);
- a researcher's own method, ``package.module:factory``: any importable ``factory(env, **settings)``
  that returns an ``envs.policy.Policy`` (docs/own_method.md). The current folder is importable,
  as with ``python -m``.

``resolve(name, settings, params)`` gives a ``Method``: what builds the policy, the settings it
runs with in full, what its points are named by (``digest``) and which code computes it
(``code``: the numerics versions of the simulator and of the method, or the source digest of an
own method's package; ``experiments.points`` never loads a point whose code differs).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import json
import os
import pathlib
import sys

import jax
import jax.numpy as jnp

import envs
import sncore
from envs.baselines import NUMERICS
from envs.policy import Policy, static_fn
from experiments.points import drop_inert_hyper
from sncore import policy as snm
from sncore import variants
from sncore.config import HYPER_FIELDS, PolicyConfig
from sncore.coords import map_to_world
from sncore.variants import VARIANTS, check_settings, variant_hyper, variant_shapes

__all__ = ["BASELINES", "METHODS", "PPO_METHODS", "Method", "is_own", "method_registry", "policy_config",
           "resolve", "socialnav_map", "source_digest"]

# baseline name -> "module:factory" under envs.baselines (factory(env, **kw) -> Policy)
BASELINES = {
    "astar": "astar:make",
    "orca": "orca:make",
    "orca_falcon": "orca_falcon:make",
    "ppo": "ppo:make",
    "ppo_proximity": "ppo:make_proximity",
}
PPO_METHODS = ("ppo", "ppo_proximity")


# every registered method: name -> "baseline" or "socialnav_map" (the family its factory comes from)
METHODS = {**{n: "baseline" for n in BASELINES}, **{n: "socialnav_map" for n in VARIANTS}}


def is_own(name: str) -> bool:
    """A researcher's own method: ``package.module:factory``."""
    return ":" in name


def policy_config(env, variant: str = "socialnav_map"):
    """SocialNav-Map's static configuration (map, window, rings) for ``env`` and ``variant``;
    refuses a scene larger than the policy's map in one line."""
    return PolicyConfig.for_env(env.cfg, **variant_shapes(variant))


def socialnav_map(shapes, settings=None, variant: str = "socialnav_map"):
    """SocialNav-Map (``sncore.policy``) as a simulator policy; params = its SNMConfig. Its
    ``explain`` returns the drawables of ``envs.policy.DRAWABLES``."""
    cfg = variants.config(shapes, variant, settings)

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


def _json_value(v):
    return v.item() if hasattr(v, "item") else v


def source_digest(module_name: str) -> str:
    """8 hex digits of the source of the package that holds ``module_name`` (every ``.py`` file
    under its top-level package, paths and bytes; a module outside a package: its file)."""
    top = importlib.import_module(module_name.split(".")[0])
    roots = [pathlib.Path(p) for p in getattr(top, "__path__", [])]
    files = sorted(f for r in roots for f in r.rglob("*.py")) if roots else [pathlib.Path(top.__file__)]
    h = hashlib.sha256()
    for f in files:
        rel = f.name if not roots else str(f.relative_to(next(r for r in roots if r in f.parents)))
        h.update(rel.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:8]


# an own method's top-level package -> its source digest when this process imported it
_IMPORTED: dict = {}


def _import_own(name: str):
    """The factory ``package.module:factory`` names; one-line errors."""
    modname, _, attr = name.partition(":")
    if not modname or not attr or not all(p.isidentifier() for p in modname.split(".") + attr.split(".")):
        raise ValueError(f"--methods: an own method is package.module:factory; got {name!r}")
    if os.getcwd() not in sys.path and "" not in sys.path:  # importable from where snmap runs, as `python -m`
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(modname)
    except ImportError as e:
        raise ValueError(f"--methods {name}: cannot import {modname!r} ({e})") from None
    _IMPORTED.setdefault(modname.split(".")[0], source_digest(modname))
    fn = module
    for part in attr.split("."):
        fn = getattr(fn, part, None)
    if not callable(fn):
        raise ValueError(f"--methods {name}: {modname} has no callable {attr!r}")
    return fn


def _accepts(fn, key: str) -> bool:
    params = inspect.signature(fn).parameters.values()
    return any(p.kind is p.VAR_KEYWORD or (p.name == key and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD))
               for p in list(params)[1:])


@dataclasses.dataclass(frozen=True)
class Method:
    """A method resolved: ``name`` as given, ``family`` (baseline, socialnav_map or own), the
    user's exact ``settings``, ``params`` (a PPO method's folder, None for the shipped ones)."""
    name: str
    family: str
    settings: dict
    params: str | None = None

    def build(self, env):
        """The method's Policy on ``env``."""
        if self.family == "socialnav_map":
            return socialnav_map(policy_config(env, self.name), self.settings, self.name)
        if self.family == "baseline":
            module, _, factory = BASELINES[self.name].partition(":")
            make = getattr(importlib.import_module(f"envs.baselines.{module}"), factory)  # on use: ppo pulls in brax
            return make(env, **({"path": self.params} if self.params else {}))
        fn = _import_own(self.name)
        try:
            pol = fn(env, **self.settings)
        except TypeError as e:
            raise ValueError(f"--methods {self.name}: its factory refused the settings {self.settings} ({e})") from None

        if not isinstance(pol, Policy):
            raise ValueError(f"--methods {self.name}: the factory returned {type(pol).__name__}, not an envs.policy.Policy")
        return pol

    def takes(self, key: str) -> bool:
        """Whether a ``--set`` field named ``key`` is one of this method's settings."""
        if self.family == "socialnav_map":

            return key in HYPER_FIELDS
        if self.family == "own":
            return _accepts(_import_own(self.name), key)
        return False

    def resolved(self, env) -> dict:
        """Every setting the method runs with, as JSON: a SocialNav-Map variant's whole Hyper and
        PolicyConfig; an own method's settings; a PPO method's params folder and digest."""
        if self.family == "socialnav_map":

            hyper = {k: _json_value(v) for k, v in dataclasses.asdict(variant_hyper(self.name, self.settings)).items()}
            return {"hyper": hyper, "shapes": dataclasses.asdict(policy_config(env, self.name))}
        if self.family == "own":
            return {"settings": dict(self.settings)}
        if self.name in PPO_METHODS:
            from envs.baselines.ppo import default_path

            return {"params": self.params or str(default_path(self.name == "ppo_proximity")),
                    "params_digest": self.params_digest()[1:]}
        return {}

    def params_digest(self) -> str:
        """For a PPO method, ``-`` and 8 hex digits of the bytes of the params it loads; else ""."""
        if self.name not in PPO_METHODS:
            return ""
        from envs.baselines.ppo import default_path

        path = self.params or default_path(self.name == "ppo_proximity")
        h = hashlib.sha256()
        for f in ("config.json", "params.npz"):
            h.update(pathlib.Path(path, f).read_bytes())
        return "-" + h.hexdigest()[:8]

    def digest(self, env) -> str:
        """What the method adds to its points' names: for a SocialNav-Map variant ``-`` and 8 hex
        digits of the Hyper and PolicyConfig it resolves to; for a PPO method its params' digest;
        for an own method the digest of its settings (none: ""); "" for the other baselines."""
        if self.family == "socialnav_map":

            doc = self.resolved(env)
            safety_on = doc["hyper"]["safety"]
            drop_inert_hyper(doc["hyper"])  # fields added later: no effect at these values
            if not safety_on:
                doc["shapes"].pop("robot_forward_m", None)
            return "-" + hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:8]
        if self.family == "own":
            if not self.settings:
                return ""
            return "-" + hashlib.sha256(json.dumps(self.settings, sort_keys=True).encode()).hexdigest()[:8]
        return self.params_digest()

    def code(self) -> dict:
        """Which code computes this method's results: the simulator's numerics version and the
        method's (a SocialNav-Map variant: ``sncore``'s; a baseline: its own in
        ``envs.baselines.NUMERICS``; an own method: ``src:`` and its package's source digest, with
        ``sncore``'s, which it may build on)."""
        if self.family == "socialnav_map":
            return {"envs": envs.NUMERICS, "sncore": sncore.NUMERICS}
        if self.family == "baseline":

            return {"envs": envs.NUMERICS, f"envs.baselines.{BASELINES[self.name].partition(':')[0]}":
                    NUMERICS[BASELINES[self.name].partition(":")[0]]}
        modname = self.name.partition(":")[0]
        top = modname.split(".")[0]
        _import_own(self.name)
        now = source_digest(modname)
        if _IMPORTED[top] != now:  # the code in memory is not the code on disk that a stamp would name
            raise ValueError(f"--methods {self.name}: the source of {top!r} changed since this process imported it; "
                             "restart the process (or reload the module) so that the code that runs is the code "
                             "its points record")
        return {"envs": envs.NUMERICS, "sncore": sncore.NUMERICS, top: "src:" + now}


def resolve(name: str, settings=None, params: str | None = None) -> Method:
    """``name`` (a registered method or ``package.module:factory``) with the user's exact
    ``settings`` ({field: value}) and a PPO ``params`` folder; one-line errors for an unknown
    name, a setting the method does not take, a switch it contradicts, params for a method
    without any."""
    settings = dict(settings or {})
    if params is not None and name not in PPO_METHODS:
        raise ValueError(f"params: only {list(PPO_METHODS)} take a params folder; got one for {name!r}")
    if is_own(name):
        _import_own(name)
        return Method(name, "own", settings)
    if name not in METHODS:
        raise ValueError(f"--methods must list names from {sorted(METHODS)} or package.module:factory; got {name!r}")
    if METHODS[name] == "socialnav_map":

        return Method(name, "socialnav_map", check_settings(name, settings))
    if settings:
        raise ValueError(f"{sorted(settings)[0]}: {name} takes no settings (a baseline; its rules are the "
                         "environment's, --env)")
    return Method(name, "baseline", {}, params)


def method_registry(params: dict | None = None):
    """Name -> factory(env, settings=None) -> Policy for every registered method (``settings``:
    exact, as ``resolve``). ``params``: {PPO method: params folder} (default: the shipped ones)."""
    params = params or {}
    return {name: (lambda n: lambda env, settings=None: resolve(n, settings, params.get(n)).build(env))(name)
            for name in METHODS}
