"""Solver time per step of SocialNav-Map's planning window: the default 192-cell window against the
released 480-cell one (``socialnav_map/released_window``: re-centred every 10 steps), on the same
recorded observations of the default preset, batch B on the host's devices (one run: compare the
two rows of one run only).

    .venv/bin/python bench/window_cost.py [BATCH] [STEPS]
"""
import os
import sys
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from envs.config import preset  # noqa: E402
from envs.env import SocialNavEnv  # noqa: E402
from experiments.bench import _record_observations, _tile  # noqa: E402
from experiments.methods import method_registry  # noqa: E402
from sncore import policy as snm  # noqa: E402


def main(batch=8, steps=30):
    env = SocialNavEnv(preset("socialnav_map"))
    reg = method_registry()
    first, obs = _record_observations(env, reg["socialnav_map"](env), min(batch, 8), steps, 0)
    f0, ob = _tile(first, batch, 0), _tile(obs, batch, 1)
    for name in ("socialnav_map", "socialnav_map/released_window"):
        cfg = reg[name](env).params

        def run_all(f0, ob, cfg=cfg):
            ps = jax.vmap(lambda o: snm.init(cfg, o))(f0)
            return jax.lax.scan(lambda ps, o: (lambda r: (r[0], r[1]))(jax.vmap(lambda p, oo: snm.act(cfg, p, oo)[:2])(ps, o)),
                                ps, ob)[1]

        fn = jax.jit(run_all)
        fn(f0, ob).block_until_ready()
        best = np.inf
        for _ in range(3):
            t = time.perf_counter()
            fn(f0, ob).block_until_ready()
            best = min(best, time.perf_counter() - t)
        print(f"{name}: window {cfg.shapes.window_cells} cells, {1e3 * best / (batch * steps):.2f} ms per episode-step "
              f"(batch {batch}, {steps} steps, best of 3)")


if __name__ == "__main__":
    a = sys.argv[1:]
    main(int(a[0]) if a else 8, int(a[1]) if len(a) > 1 else 30)
