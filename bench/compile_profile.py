"""Where a pool program's build time goes: trace + lower and XLA compile of the pieces of one
SocialNav-Map (or A*) pool program, from an empty compilation cache, with each lowered module's
size in StableHLO lines.

    SNMAP_CACHE_DIR= .venv/bin/python bench/compile_profile.py [socialnav_map|astar] [preset] [slots]

Prints one row per piece: the reset, the simulator step, the policy's init and act, and the
pool's init and segment programs (the last is what a command compiles).
"""

import os
import sys
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from envs import rollout  # noqa: E402
from experiments.run import EnvSpec  # noqa: E402
from experiments.methods import resolve  # noqa: E402
from experiments.points import episode_keys  # noqa: E402

jax.config.update("jax_compilation_cache_dir", None)


def build(name, fn, *args, **kw):
    t = time.perf_counter()
    low = jax.jit(fn, **kw).lower(*args)
    t1 = time.perf_counter()
    low.compile()
    t2 = time.perf_counter()
    lines = low.as_text().count("\n")
    print(f"| {name} | {t1 - t:.1f} | {t2 - t1:.1f} | {lines} |", flush=True)
    return t2 - t


def main():
    method = sys.argv[1] if len(sys.argv) > 1 else "socialnav_map"
    preset = sys.argv[2] if len(sys.argv) > 2 else "socialnav_map"
    slots = int(sys.argv[3]) if len(sys.argv) > 3 else 16
    env = EnvSpec(preset=preset).build()
    pol = resolve(method).build(env)
    if not pol.reads_depth:
        env = env.without_depth()
    key = jax.random.PRNGKey(0)
    st = jax.jit(env.reset)(key)
    print(f"{method}, preset {preset}, {slots} slots over {len(jax.devices())} devices\n")
    print("| piece | trace + lower s | compile s | StableHLO lines |\n|---|---|---|---|")
    build("env.reset", env.reset, key)
    build("env.step", env.step, st, jnp.int32(1))
    build("policy.init", lambda s: pol.init(pol.params, s.obs, s.pipeline_state), st)
    ps = jax.jit(lambda s: pol.init(pol.params, s.obs, s.pipeline_state))(st)
    build("policy.act", lambda p, s: pol.act(pol.params, p, s.obs, s.pipeline_state), ps, st)
    n_dev = len(jax.devices())
    s_loc = max(1, slots // n_dev)
    init, segment = rollout._programs(env, pol, False, s_loc, n_dev)
    keys = episode_keys(0, 8 * n_dev)
    n_valid = np.full(n_dev, 8, np.int32)
    t = time.perf_counter()
    low = init.lower(keys, n_valid, pol.params)
    t1 = time.perf_counter()
    comp = low.compile()
    t2 = time.perf_counter()
    print(f"| pool init | {t1 - t:.1f} | {t2 - t1:.1f} | {low.as_text().count(chr(10))} |", flush=True)
    carry = comp(keys, n_valid, pol.params)
    t = time.perf_counter()
    low = segment.lower(carry, keys, n_valid, pol.params, jnp.int32(25))
    t1 = time.perf_counter()
    low.compile()
    t2 = time.perf_counter()
    print(f"| pool segment | {t1 - t:.1f} | {t2 - t1:.1f} | {low.as_text().count(chr(10))} |", flush=True)


if __name__ == "__main__":
    main()
