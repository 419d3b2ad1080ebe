"""Episode pools: S slots step in a compiled loop, a finished slot takes the next pending episode.

Each slot is stepped with a real branch (``lax.cond`` inside a sequential loop over slots, the
slots' states stacked in the loop carry and updated in place), so a slot whose episode ended,
or that has nothing left to run, costs (almost) nothing, and a
run ends as soon as every episode is done instead of at ``max_steps``. An episode's result
depends only on its key (episode ``i`` of a run uses ``keys[i]``): the same for any slot
count, any device count and with or without refilling.

A run is a sequence of compiled *segments* of at most ``segment_steps`` steps; between two
segments the host reads how many episodes have finished (progress with an ETA). The pool is
split over the JAX devices (``shard_map``): device ``d`` runs a contiguous block of episodes
with its own slots, so the same code runs on 1 or several CPU devices or GPUs. After
``jax.distributed.initialize()`` (several processes, e.g. one per host) the blocks are laid out
over every process's local devices in process order; each process runs its own blocks and the
results are gathered (``process_allgather``), so every process returns the whole run.
"""

from __future__ import annotations

import dataclasses
import functools

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from envs.metrics import episode_metrics

__all__ = ["MAX_REDRAWS", "POOLS", "default_pool", "reset_with_redraws", "rollout_batch", "run_episodes"]

MAX_REDRAWS = 8  # an episode whose sampling failed (ep.ok False) is redrawn up to this often


@flax.struct.dataclass
class _Slot:
    state: object  # brax State
    pstate: object  # policy state
    idx: jax.Array  # int32 local episode index
    active: jax.Array  # bool
    redraws: jax.Array  # int32 redraws this episode needed
    rec: object  # trajectory buffers (record) or None


@flax.struct.dataclass
class _Carry:
    slots: _Slot
    out: dict  # per-episode results [E_loc, ...]
    next: jax.Array  # int32 [1] next local episode to start
    done: jax.Array  # int32 [1] finished episodes
    t: jax.Array  # int32 [1] steps taken by this device


def reset_shape(env, key):
    """The shapes and dtypes of ``env.reset(key)``'s state (``jax.eval_shape``), traced once per
    environment and key type: tracing a reset costs about a second, and a pool program needs its
    shapes in several places."""
    return _reset_shape(env, tuple(key.shape), key.dtype)


@functools.lru_cache(maxsize=64)
def _reset_shape(env, shape, dtype):
    return jax.eval_shape(env.reset, jax.ShapeDtypeStruct(shape, dtype))


def reset_with_redraws(env, key):
    """Reset with redraws: attempt 0 uses ``key`` itself, attempt a > 0 ``fold_in(key, a)``.
    One traced ``env.reset`` (inside the loop), so the program holds a single copy of it."""
    proto = reset_shape(env, key)
    st0 = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), proto)

    def cond(c):
        a, st = c
        return (a < 0) | ((~st.pipeline_state.ep.ok) & (a < MAX_REDRAWS))

    def body(c):
        a, _ = c
        a = a + 1
        k = jnp.where(a == 0, key, jax.random.fold_in(key, a))
        return a, env.reset(k)

    a, st = jax.lax.while_loop(cond, body, (jnp.int32(-1), st0))
    return st, a


def humans_pose(sim):
    """The humans' (x, y, heading) [N, 3] of a simulator state (m, rad): what a recorded run keeps."""
    return jnp.concatenate([sim.humans.xy, sim.humans.heading[:, None]], -1)


def _result(env, sim, redraws, rec, summary=None, pstate=None):
    res = {"success": env.success(sim), "collided": sim.collided, "geodesic_m": sim.ep.geodesic_m,
           "path_m": sim.path_m, "steps": sim.t, "psc_steps": sim.psc_steps,
           "has_humans": jnp.any(sim.ep.human_valid), "min_human_m": sim.min_human_m,
           "bumps": sim.bumps, "ok": sim.ep.ok, "redraws": redraws,
           # disturbance (0 when the humans ignore the robot: by construction)
           "human_deviation_m": (jnp.float32(0.0) if sim.dev_sum is None
                                 else sim.dev_sum / jnp.maximum(sim.t, 1).astype(jnp.float32)),
           "human_extra_path_m": jnp.float32(0.0) if sim.extra_path is None else sim.extra_path,
           "stopped": sim.stopped,
           **{f"tally_{f.name}": getattr(sim.tally, f.name) for f in dataclasses.fields(sim.tally)}}
    if rec is not None:
        res.update(rec)
        res["start"] = sim.ep.start
        res["goal"] = sim.ep.goal
        res["human_valid"] = sim.ep.human_valid
        res["occupancy"] = sim.ep.heights > 0
    if summary is not None:
        res.update({f"summary_{k}": v for k, v in summary(pstate).items()})
    return res


def _device_program(env, policy, record: bool, n_slots: int, pool: str = "serial"):
    """(init, segment) for one device's block of episodes; ``pool``: "serial" (slots stepped one
    after another, each behind a real branch) or "lockstep" (all slots vmapped, masked)."""
    T = env.cfg.max_steps
    n_refill = max(1, -(-n_slots // 16))  # lockstep: slots refilled per loop step (resets vmapped)

    def new_slot(params, key, idx, active):
        st, redraws = reset_with_redraws(env, key)
        return fill_slot(params, st, redraws, idx, active)

    def fill_slot(params, st, redraws, idx, active):
        ps = policy.init(params, st.obs, st.pipeline_state)
        rec = None
        if record:
            sim = st.pipeline_state
            N = sim.humans.xy.shape[0]
            rec = {"robot": jnp.zeros((T + 1, 3), jnp.float32).at[0].set(sim.pose),
                   "humans": jnp.zeros((T + 1, N, 3), jnp.float32).at[0].set(humans_pose(sim)),
                   "present": jnp.zeros((T + 1, N), bool).at[0].set(sim.humans.present),
                   "actions": jnp.full((T,), -1, jnp.int32)}
        return _Slot(state=st, pstate=ps, idx=jnp.int32(idx), active=jnp.bool_(active),
                     redraws=redraws, rec=rec)

    def step_slot(params, s: _Slot) -> _Slot:
        st = s.state
        sim = st.pipeline_state
        ps, a = policy.act(params, s.pstate, st.obs, sim)
        st2 = env.step(st, a)
        rec = s.rec
        if record:
            s2 = st2.pipeline_state
            rec = {"robot": rec["robot"].at[sim.t + 1].set(s2.pose),
                   "humans": rec["humans"].at[sim.t + 1].set(humans_pose(s2)),
                   "present": rec["present"].at[sim.t + 1].set(s2.humans.present),
                   "actions": rec["actions"].at[sim.t].set(a)}
        return s.replace(state=st2, pstate=ps, rec=rec)

    def init(keys, n_valid, params):
        # empty slots: the first segment fills them (resets live in one place only, which
        # keeps the compiled programs small)
        E = keys.shape[0]
        # (the slot's shapes from the cached reset shapes: init traces no reset of its own)
        proto = jax.eval_shape(lambda st: fill_slot(params, st, jnp.int32(0), 0, False), reset_shape(env, keys[0]))
        slots = jax.tree_util.tree_map(lambda x: jnp.zeros((n_slots,) + x.shape, x.dtype), proto)
        res = jax.eval_shape(lambda s: _result(env, s.state.pipeline_state, s.redraws, s.rec, policy.summary,
                                               s.pstate), proto)
        out = jax.tree_util.tree_map(lambda x: jnp.zeros((E,) + x.shape, x.dtype), res)
        z = jnp.zeros((1,), jnp.int32)
        return _Carry(slots=slots, out=out, next=z, done=z, t=z)

    def segment(carry: _Carry, keys, n_valid, params, n_steps):
        E = keys.shape[0]

        def body(c: _Carry):
            # Slots stay stacked in the loop carry and each is updated in place: a slot is
            # sliced out only inside the branch that steps it, and the episode's constant
            # arrays (floor plan, route fields: most of its bytes) are never written back.
            tm = jax.tree_util.tree_map

            def put(slots, i, s, keep_ep: bool):
                new = tm(lambda x, y: x.at[i].set(y), slots, s)
                if keep_ep:
                    ps = new.state.pipeline_state.replace(ep=slots.state.pipeline_state.ep)
                    new = new.replace(state=new.state.replace(pipeline_state=ps))
                return new

            def one(i, cc):
                slots, out, nxt, n_fin = cc
                act = slots.active[i]
                slots = jax.lax.cond(act, lambda sl: put(sl, i, step_slot(params, tm(lambda x: x[i], sl)), True),
                                     lambda sl: sl, slots)
                s = tm(lambda x: x[i], slots)
                fin = act & s.state.pipeline_state.done
                res = _result(env, s.state.pipeline_state, s.redraws, s.rec, policy.summary, s.pstate)
                out = tm(lambda o, r: o.at[jnp.where(fin, s.idx, E)].set(r, mode="drop"), out, res)
                # a slot that just finished, or one still empty, takes the next pending episode
                take = (fin | ~act) & (nxt < n_valid)
                slots = jax.lax.cond(
                    take, lambda sl: put(sl, i, new_slot(params, keys[jnp.minimum(nxt, E - 1)], nxt, True), False),
                    lambda sl: sl.replace(active=sl.active.at[i].set(act & ~fin)), slots)
                return slots, out, nxt + take.astype(jnp.int32), n_fin + fin.astype(jnp.int32)

            slots, out, nxt, n_fin = jax.lax.fori_loop(0, n_slots, one, (c.slots, c.out, c.next[0], jnp.int32(0)))
            return _Carry(slots=slots, out=out, next=nxt.reshape(1), done=c.done + n_fin, t=c.t + 1)

        def body_lockstep(c: _Carry):
            # Every slot steps at once (vmap); finished and empty slots compute too and are
            # masked out. Refills: at most ``n_refill`` slots per loop step take the next
            # pending episodes (their resets vmapped together, skipped when none is due), so a
            # reset is not paid by every slot on every step.
            tm = jax.tree_util.tree_map
            slots = c.slots
            act = slots.active
            stepped = jax.vmap(lambda s: step_slot(params, s))(slots)

            def pick(new, old):
                return jnp.where(act.reshape(act.shape + (1,) * (new.ndim - 1)), new, old)

            ep = slots.state.pipeline_state.ep  # the episode's constants: never written back
            slots = tm(pick, stepped, slots)
            slots = slots.replace(state=slots.state.replace(pipeline_state=slots.state.pipeline_state.replace(ep=ep)))
            fin = act & slots.state.pipeline_state.done
            res = jax.vmap(lambda s: _result(env, s.state.pipeline_state, s.redraws, s.rec, policy.summary,
                                             s.pstate))(slots)
            out = tm(lambda o, r: o.at[jnp.where(fin, slots.idx, E)].set(r, mode="drop"), c.out, res)
            slots = slots.replace(active=act & ~fin)
            nxt = c.next[0]
            # the free slots, in slot order, take episodes nxt, nxt + 1, ... (at most n_refill)
            free = ~slots.active
            rank = jnp.cumsum(free.astype(jnp.int32)) - 1
            take = free & (rank < n_refill) & (nxt + rank < n_valid)
            n_take = jnp.sum(take.astype(jnp.int32))
            where_k = jnp.nonzero(take, size=n_refill, fill_value=n_slots)[0]  # [K] slot of the k-th refill
            ep_k = nxt + jnp.arange(n_refill, dtype=jnp.int32)

            def refill(sl):
                new = jax.vmap(lambda k, i: new_slot(params, k, i, True))(keys[jnp.minimum(ep_k, E - 1)], ep_k)
                return tm(lambda x, y: x.at[where_k].set(y, mode="drop"), sl, new)

            slots = jax.lax.cond(n_take > 0, refill, lambda sl: sl, slots)
            n_fin = jnp.sum(fin.astype(jnp.int32))
            return _Carry(slots=slots, out=out, next=(nxt + n_take).reshape(1), done=c.done + n_fin, t=c.t + 1)

        t_end = carry.t[0] + n_steps
        pending = lambda c: jnp.any(c.slots.active) | (c.next[0] < n_valid)  # noqa: E731
        return jax.lax.while_loop(lambda c: (c.t[0] < t_end) & pending(c),
                                  body_lockstep if pool == "lockstep" else body, carry)

    return init, segment


POOLS = ("serial", "lockstep")


def default_pool() -> str:
    """The faster pool for the default backend: serial on CPU, lockstep on GPU and TPU."""
    return "serial" if jax.default_backend() == "cpu" else "lockstep"


@functools.lru_cache(maxsize=16)
def compiled_programs(env, init_fn, act_fn, record: bool, n_slots: int, n_dev: int, summary_fn=None,
                      pool: str = "serial", parallel: bool = False):
    """The jitted (init, segment) programs of the pool for a policy's init/act (and summary), cached
    so that runs with equal arguments (hashable ``static_fn`` wrappers) share them. ``parallel``:
    trace inside ``parallel_vmap()`` (the solver's loops batch natively under the lockstep vmap)."""
    from envs.policy import Policy
    from sncore.eikonal import parallel_vmap

    init, segment = _device_program(env, Policy(init_fn, act_fn, summary=summary_fn), record, n_slots, pool)

    def init_d(k, n, p):
        with parallel_vmap(parallel):
            return init(k, n[0], p)

    def seg_d(c, k, n, p, s):
        with parallel_vmap(parallel):
            return segment(c, k, n[0], p, s)

    if n_dev == 1:
        return jax.jit(init_d), jax.jit(seg_d, donate_argnums=0)
    mesh = Mesh(np.array(jax.local_devices()[:n_dev]), ("d",))
    B, R = PartitionSpec("d"), PartitionSpec()
    init_s = jax.shard_map(init_d, mesh=mesh, in_specs=(B, B, R), out_specs=B, check_vma=False)
    seg_s = jax.shard_map(seg_d, mesh=mesh, in_specs=(B, B, B, R, R), out_specs=B, check_vma=False)
    return jax.jit(init_s), jax.jit(seg_s, donate_argnums=0)


def _layout(E: int, slots: int, devices: int | None):
    """(processes, this process, devices per process, episodes per device, slots per device)."""
    n_proc, proc = jax.process_count(), jax.process_index()
    n_local = len(jax.local_devices())
    # devices per process, the same in every process; the run is laid out as on n_proc * n_dev devices
    n_dev = max(1, min(devices or n_local, n_local, -(-E // n_proc)))
    e_loc = -(-E // (n_proc * n_dev))
    s_loc = max(1, min(-(-slots // (n_proc * n_dev)), e_loc))
    return n_proc, proc, n_dev, e_loc, s_loc


def _bucket(n: int) -> int:
    """The buffer size that holds n episodes: the next power of two, at least 8."""
    return max(8, 1 << (int(n) - 1).bit_length())


def _programs(env, policy, record, s_loc, n_dev, pool="serial", parallel=False):
    if not policy.reads_depth:
        env = env.without_depth()
    extra = {} if pool == "serial" and not parallel else {"pool": pool, "parallel": parallel}
    if policy.summary is None:  # (the common call, as the test of a broken pool replaces it)
        return compiled_programs(env, policy.init, policy.act, record, s_loc, n_dev, **extra)
    return compiled_programs(env, policy.init, policy.act, record, s_loc, n_dev, policy.summary, **extra)


def run_episodes(env, policy, keys, slots: int = 64, record: bool = False, devices: int | None = None,
                 segment_steps: int = 25, on_progress=None, pool: str | None = None, parallel: bool | None = None):
    """Run episode ``i`` from ``keys[i]`` for every i; numpy per-episode results.

    Args:
      env: SocialNavEnv. policy: ``envs.baselines.Policy`` (its ``params`` are traced).
      keys: PRNG keys [E, 2]. slots: episodes in flight (split over the devices).
      record: also return trajectories robot [E, T+1, 3], humans [E, T+1, N, 3], actions [E, T]
        (-1 after the end), start, goal, human_valid, occupancy.
      devices: JAX devices to split the episodes over (default all, fewer when E is smaller).
      on_progress: called with the number of finished episodes after each segment.
      pool: "serial" (slots stepped one after another behind real branches: the fast layout on
        CPU) or "lockstep" (all slots of a device vmapped, finished ones masked: the layout for
        GPUs); default ``default_pool()``. The results are the same.
      parallel: lockstep only: the solver's loops batch natively (``parallel_vmap``) instead of
        grid by grid; default on for GPU and TPU, off on CPU.

    Returns a dict of arrays [E, ...] (success, collided, geodesic_m, path_m, steps, psc_steps,
    has_humans, min_human_m, bumps, ok, redraws), ``summary_<name>`` for each value a policy's
    ``summary`` returns, plus ``metrics`` (``episode_metrics``).
    """
    pool = default_pool() if pool is None else pool
    if pool not in POOLS:
        raise ValueError(f"pool must be one of {POOLS}; got {pool!r}")
    parallel = (pool == "lockstep" and jax.default_backend() != "cpu") if parallel is None else bool(parallel)
    if parallel and pool != "lockstep":
        raise ValueError("parallel: only the lockstep pool batches the solver natively (pool='lockstep')")
    keys = jnp.asarray(keys)
    E = int(keys.shape[0])
    n_proc, proc, n_dev, e_loc, s_loc = _layout(E, slots, devices)
    first = proc * n_dev * e_loc  # this process's blocks: global devices proc * n_dev ... + n_dev - 1
    keys = keys[first:first + n_dev * e_loc]
    pad = n_dev * e_loc - int(keys.shape[0])
    fill = keys[:1] if keys.shape[0] else jnp.zeros((1, 2), jnp.uint32)
    if pad:
        keys = jnp.concatenate([keys, jnp.broadcast_to(fill, (pad,) + fill.shape[1:]).astype(keys.dtype)])
    # Each device's block of e_loc episodes sits in a buffer of e_buf (a power of two): runs of
    # 100 or 128 episodes, or 2, 3 or 4, share one compiled program; the padding never starts.
    e_buf = _bucket(e_loc)
    keys = keys.reshape((n_dev, e_loc) + keys.shape[1:])
    keys = jnp.concatenate([keys, jnp.broadcast_to(fill.astype(keys.dtype), (n_dev, e_buf - e_loc) + keys.shape[2:])],
                           axis=1).reshape((n_dev * e_buf,) + keys.shape[2:])
    n_valid = np.clip(E - e_loc * (proc * n_dev + np.arange(n_dev)), 0, e_loc).astype(np.int32)
    init, segment = _programs(env, policy, record, s_loc, n_dev, pool, parallel)
    carry = init(keys, n_valid, policy.params)
    # a device takes at most one loop step per step of its episodes plus one per refill
    most = e_loc * (env.cfg.max_steps + 2) + 1
    stepped = 0
    while True:
        carry = segment(carry, keys, n_valid, policy.params, jnp.int32(segment_steps))
        t = np.asarray(carry.t)
        done, moved = np.sum(np.asarray(carry.done)), np.sum(t, dtype=np.int64)
        if n_proc > 1:  # every process steps until the whole run is done: progress is global
            done, moved = np.sum(_allgather(np.array([done, moved], np.int64)), axis=0)
        if on_progress is not None:
            on_progress(int(done))
        if done >= E:
            break
        # a bug must fail loudly, not spin: nothing stepped although episodes are unfinished,
        # or a device stepped more than its episodes can take
        if moved == stepped or t.max() > most:
            raise RuntimeError(f"episode pool stalled: {E - int(done)} of {E} episodes unfinished after "
                               f"{int(t.max())} loop steps (at most {most}); this is a bug in the pool")
        stepped = moved
    # every leaf is per episode: [n_dev * e_buf, ...] -> each block's first e_loc: [n_dev * e_loc, ...]
    out = jax.tree_util.tree_map(
        lambda x: np.asarray(x).reshape((n_dev, e_buf) + x.shape[1:])[:, :e_loc].reshape((n_dev * e_loc,) + x.shape[1:]),
        carry.out)
    if n_proc > 1:
        out = jax.tree_util.tree_map(lambda x: _allgather(x, tiled=True), out)
    out = jax.tree_util.tree_map(lambda x: x[:E], out)
    out["metrics"] = {k: np.asarray(v) for k, v in episode_metrics(
        out["success"], out["collided"], out["geodesic_m"], out["path_m"], out["steps"],
        out["psc_steps"], out["has_humans"], out["min_human_m"], out["bumps"],
        out["human_deviation_m"], out["human_extra_path_m"],
        social={"stopped": out["stopped"], **{k[6:]: v for k, v in out.items() if k.startswith("tally_")}},
        cfg=env.cfg).items()}
    return out


def _allgather(x, tiled: bool = False):
    """Every process's ``x``, concatenated along axis 0 in process order (``tiled``) or stacked."""
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=tiled))


def rollout_batch(env, policy, keys, record: bool = False, slots: int | None = None):
    """All episodes of ``keys`` (see ``run_episodes``; by default every episode has a slot)."""
    return run_episodes(env, policy, keys, slots=slots or int(np.shape(keys)[0]), record=record)
