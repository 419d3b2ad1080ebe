"""How often the planner's inputs of a SocialNav-Map step are bit for bit those of the step before
(#26, exact reuse of unchanged fields): the planning window's obstacles, its origin (with the
window centred on the robot every step: the robot's cell) and the goal in the window.

    .venv/bin/python bench/reuse_frequency.py [EPISODES] [STEPS] [PRESET]

Prints the share of live steps (and of turning steps) whose inputs equal the previous step's:
the share of Eikonal solves an exact reuse could skip.
"""
import os
import sys

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from envs.config import preset  # noqa: E402
from envs.env import SocialNavEnv  # noqa: E402
from experiments.methods import method_registry  # noqa: E402
from experiments.points import episode_keys  # noqa: E402
from sncore import policy as snm  # noqa: E402


def main(n=64, steps=100, name="socialnav_map"):
    env = SocialNavEnv(preset(name))
    cfg = method_registry()["socialnav_map"](env).params
    W = cfg.shapes.window_cells

    def one(key):
        st = env.reset(key)
        ps = snm.init(cfg, st.obs)

        def body(c, _):
            st, ps, prev_obst, prev_origin, prev_goal, alive = c
            ps2, a, info = snm.act(cfg, ps, st.obs)
            same = (jnp.array_equal(info["obstacles"], prev_obst) & jnp.array_equal(info["window_origin"], prev_origin)
                    & jnp.array_equal(info["goal_window"], prev_goal))
            st2 = env.step(st, a)
            return ((st2, ps2, info["obstacles"], info["window_origin"], info["goal_window"],
                     alive & ~st2.pipeline_state.done), (same & alive, alive, a))

        init = (st, ps, jnp.zeros((W, W), bool), jnp.full(2, -1, jnp.int32), jnp.zeros(2), jnp.bool_(True))
        return jax.lax.scan(body, init, None, length=steps)[1]

    same, alive, acts = map(np.asarray, jax.jit(jax.vmap(one))(episode_keys(0, n)))
    turn = alive & (acts >= 2)
    print(f"{name}: {n} episodes, first {steps} steps: {alive.sum()} live steps, {same.sum()} "
          f"({100 * same.sum() / alive.sum():.2f}%) with the planner's inputs of the step before; "
          f"turning steps: {100 * (same & turn).sum() / max(1, turn.sum()):.2f}% of {turn.sum()}")


if __name__ == "__main__":
    a = sys.argv[1:]
    main(int(a[0]) if a else 64, int(a[1]) if len(a) > 1 else 100, a[2] if len(a) > 2 else "socialnav_map")
