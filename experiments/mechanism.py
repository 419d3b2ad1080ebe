"""What a variant changes in the robot's behaviour, measured: on the full method's own episodes,
the share of steps at which a variant, fed the same observations, would act differently.

``shadowed(lead, shadows)`` is a Policy that acts as ``lead`` while every shadow policy is stepped on
the same observations; each step where a shadow's action differs from the lead's is counted (its
``summary``). After each step a shadow's record of its previous action is set to the action
taken (SocialNav-Map's ``PolicyState.last``), so that its bump and stuck logic reads the trajectory
that happened, not the one it would have made. The lead's trajectory, and so every result of the
run, is the lead's alone.
"""

from __future__ import annotations

import hashlib
import json
import pathlib
import sys

import jax.numpy as jnp
import numpy as np

from envs.policy import Policy, static_fn
from envs.rollout import run_episodes
from experiments.files import write_json
from experiments.methods import resolve
from experiments.points import code_stamp, episode_keys, fingerprint, stamp_changes
from experiments.progress import Progress
from experiments.stats import summarise

__all__ = ["differing_steps", "measure", "shadowed"]


def shadowed(lead: Policy, shadows: list[Policy]) -> Policy:
    """``lead`` acting, each of ``shadows`` stepped alongside (see the module); summary
    ``differs_<i>``: int32 steps at which shadow i's action differed from the lead's."""
    n = len(shadows)
    pols = (lead, *shadows)

    def init(params, obs, sim):
        states = tuple(p.init(q, obs, sim) for p, q in zip(pols, params))
        return states, jnp.zeros((n,), jnp.int32)

    def act(params, ps, obs, sim):
        states, diffs = ps
        s0, a = pols[0].act(params[0], states[0], obs, sim)
        new, diff = [s0], []
        for p, q, s in zip(pols[1:], params[1:], states[1:]):
            s2, b = p.act(q, s, obs, sim)
            if hasattr(s2, "last"):  # the action taken, not the one it would have taken
                s2 = s2.replace(last=jnp.asarray(a, s2.last.dtype))
            new.append(s2)
            diff.append(jnp.asarray(b != a, jnp.int32))
        return (tuple(new), diffs + jnp.stack(diff)), a

    def summary(ps):
        return {f"differs_{i}": ps[1][i] for i in range(n)}

    key = tuple((p.init, p.act) for p in pols)
    return Policy(static_fn(init, key), static_fn(act, key), tuple(p.params for p in pols),
                  reads_depth=any(p.reads_depth for p in pols), summary=static_fn(summary, n))


def differing_steps(out: dict, n: int) -> list[dict]:
    """Per shadow, from a ``run_episodes`` result of a ``shadowed`` policy: the share of all steps
    (pooled over episodes) whose action differed, and the episodes' mean share with a 95% normal
    interval."""
    steps = np.asarray(out["steps"], np.float64)
    res = []
    for i in range(n):
        d = np.asarray(out[f"summary_differs_{i}"], np.float64)
        s = summarise(d / np.maximum(steps, 1.0), np.zeros(len(d), int))
        res.append({"pooled": float(d.sum() / max(steps.sum(), 1.0)), "mean": s["mean"], "ci95": s["ci95"],
                    "episodes": len(d)})
    return res


def measure(env, full: str, variants: list[str], episodes: int, seed: int, batch: int, settings=None,
            folder=None) -> dict:
    """{variant: differing_steps entry} for ``variants`` shadowing ``full`` on episodes 0..E-1 of
    ``seed`` (the keys ``snmap evaluate`` uses), every method with the user's ``settings``. With
    ``folder`` the result is written there as ``mechanism_<full>-seed<s>-<fingerprint>-<digest>.json``
    (atomically, with the code that computed it) and read back on a rerun by the same code."""


    methods = [resolve(m, settings) for m in [full, *variants]]
    code = code_stamp(methods[0].code())
    path = None
    if folder is not None:
        tag = hashlib.sha256("".join(m.digest(env) for m in methods).encode()).hexdigest()[:8]
        path = pathlib.Path(folder) / f"mechanism_{full.replace('/', '_')}-seed{seed}-{fingerprint(env, episodes)}-{tag}.json"
        if path.exists():
            doc = json.loads(path.read_text())
            changed = stamp_changes(doc.get("code"), code)
            if doc.get("episodes") == episodes and not changed:
                return doc["variants"]
            if changed:
                print(f"{path} was computed by other code ({changed}); it will be recomputed", file=sys.stderr)
    pol = shadowed(methods[0].build(env), [m.build(env) for m in methods[1:]])
    with Progress(episodes, f"mechanism {full} seed {seed}") as bar:
        out = run_episodes(env, pol, episode_keys(seed, episodes), slots=batch, on_progress=bar.set)
    res = dict(zip(variants, differing_steps(out, len(variants))))
    if path is not None:
        write_json(path, {"full": full, "seed": seed, "episodes": episodes, "variants": res, "code": code})
    return res
