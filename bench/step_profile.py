"""Where a SocialNav-Map policy step's time goes, on one device, one episode at a time (the serial
pool's layout). Episodes are recorded (the policy's state and observation before every step),
then each stage runs alone in a compiled loop over the recorded inputs of every step, so that a
stage's time is its own (a stage replaced by a stand-in would change what the later stages do);
the whole step, the simulator's step and a reset are timed the same way.

    .venv/bin/python bench/step_profile.py [episodes] [steps] [preset] [method]

ms per episode-step (median of 3 timed passes); "rest" is the whole step less the stages listed.
"""

import os
import sys
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from experiments.bench import _record_observations  # noqa: E402
from experiments.methods import resolve  # noqa: E402
from experiments.run import EnvSpec  # noqa: E402
from sncore import coords, dynamic, planner, policy as snm, prediction, projection  # noqa: E402
from sncore.eikonal import distance_field  # noqa: E402


def _median_ms(fn, *args, per=1):
    jax.block_until_ready(fn(*args))
    runs = []
    for _ in range(3):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        runs.append(time.perf_counter() - t)
    return float(np.median(runs)) / per * 1e3


def main():
    n_ep = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 60
    preset = sys.argv[3] if len(sys.argv) > 3 else "socialnav_map"
    method = sys.argv[4] if len(sys.argv) > 4 else "socialnav_map"
    env = EnvSpec(preset=preset).build()
    pol = resolve(method).build(env)
    cfg = pol.params
    c, h = cfg.shapes, cfg.hyper
    W = c.window_cells
    firsts, obs = _record_observations(env, pol, n_ep, steps, 0)

    def episode(first, ob):  # the states before each step, and the window's planning inputs
        st = snm.init(cfg, first)

        def body(s, o):
            s2, a, info = snm.act(cfg, s, o)
            agent = coords.world_to_map(o["pose"][:2], s.start, c)
            off = jnp.stack([info["window_origin"][1], info["window_origin"][0]]).astype(jnp.float32)
            return s2, (s, info["obstacles"], agent - off, info["goal_window"])

        return jax.lax.scan(body, st, ob)[1]

    rec = jax.jit(jax.vmap(episode, in_axes=(0, 1)))(firsts, obs)
    states, obst, agent_l, goal_w = rec
    flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731  [episodes * steps, ...]
    states = jax.tree_util.tree_map(flat, states)
    obs_f = jax.tree_util.tree_map(lambda x: flat(jnp.swapaxes(x, 0, 1)), obs)
    obst, agent_l, goal_w = flat(obst), flat(agent_l), flat(goal_w)
    free, source = jax.jit(jax.vmap(lambda o, a, g: planner.traversable(o, a, g, h.dilation, h.goal_dilation,
                                                                         c.max_dilation_cells)))(obst, agent_l, goal_w)
    n = free.shape[0]

    def looped(fn):  # fn over every recorded step, one after another (as the serial pool runs them)
        return jax.jit(lambda *xs: jax.lax.scan(lambda carry, x: (carry, fn(*x)), 0, xs)[1])

    def whole(s, o):
        return snm.act(cfg, s, o)[1]

    def project(s, o):
        return projection.update_static_map(s.static_map, o["depth"], o["pose"], s.start, c, h.released_clearing)

    def stamp(s, o):
        hx, hv = prediction.push_history(s.hist_xy, s.hist_valid, o["humans_xy"], o["humans_valid"])
        s = s.replace(hist_xy=hx, hist_valid=hv)
        centres, radii, mask, _, life = snm.predicted_disks(cfg, s, o)
        return dynamic.stamp_disks(s.expire, coords.world_to_map(centres, s.start, c), radii, mask, s.t, life,
                                   c.max_disk_cells)

    def trav(o, a, g):
        return planner.traversable(o, a, g, h.dilation, h.goal_dilation, c.max_dilation_cells)

    rows = [("policy step (whole)", looped(whole), (states, obs_f)),
            ("depth -> static map (projection)", looped(project), (states, obs_f)),
            ("predictions and disk stamping", looped(stamp), (states, obs_f)),
            ("traversable map (dilation, sources)", looped(trav), (obst, agent_l, goal_w)),
            ("around cost", looped(lambda f: planner.around_cost(f)), (free,)),
            ("Eikonal solve (the first)", looped(lambda f, s: distance_field(f, s)), (free, source))]
    print(f"{method}, preset {preset}, {n_ep} episodes x {steps} recorded steps, 1 device, window {W}\n")
    print("| part | ms per episode-step |\n|---|---|")
    times = {}
    for name, fn, args in rows:
        times[name] = _median_ms(fn, *args, per=n)
        print(f"| {name} | {times[name]:.3f} |", flush=True)
    rest = times["policy step (whole)"] - sum(v for k, v in times.items() if k != "policy step (whole)")
    print(f"| rest (window, second solve when no path, short-term goal, safety, ...) | {rest:.3f} |")

    def sim(key):
        st = env.reset(key)
        acts = jax.random.randint(jax.random.fold_in(key, 1), (steps,), 1, 4)
        return jax.lax.scan(lambda s, a: (env.step(s, a), s.pipeline_state.t), st, acts)[1]

    keys = jax.random.split(jax.random.PRNGKey(1), n_ep)
    r = jax.jit(env.reset)
    t_reset = _median_ms(jax.jit(lambda ks: jax.lax.map(env.reset, ks)), keys, per=n_ep)
    t_sim = _median_ms(jax.jit(lambda ks: jax.lax.map(sim, ks)), keys, per=n_ep * steps)
    del r
    print(f"| simulator step (random actions; its reset once per {steps} steps included) | {t_sim:.3f} |")
    print(f"| a reset (ms per episode) | {t_reset:.1f} |")


if __name__ == "__main__":
    main()
