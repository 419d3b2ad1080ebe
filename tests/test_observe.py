"""Observation tiers: the ``noisy`` tier's detector and tracker against the ``fov`` tier on the
same episodes (the same motion: the draws of the tracker never touch the simulator's keys)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.config import NoisyObsConfig
from envs.env import SocialNavEnv
from tests.test_presets import small

T = 60


def _run(observe, noise=NoisyObsConfig()):
    cfg = dataclasses.replace(small("socialnav_map", max_humans=4, min_humans=4, area_per_human_m2=6.0),
                              max_steps=T + 5, observe=observe, obs_noise=noise)
    env = SocialNavEnv(cfg).without_depth()
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(3), i))(np.arange(32))
    acts = jnp.asarray(np.tile([1, 1, 2, 1, 3, 1, 2, 2], T // 8 + 1)[:T], jnp.int32)

    def one(key):
        st = env.reset(key)

        def seen(st):
            s = st.pipeline_state
            # (a finished episode's state is frozen: its steps after the end repeat the last one)
            live = ~s.done | (s.t == 0)
            return (st.obs["humans_xy"], st.obs["humans_valid"], s.humans.xy, env.visible(s) & s.ep.human_valid,
                    jnp.broadcast_to(live, s.ep.human_valid.shape))

        def body(st, a):
            st = env.step(st, a)
            return st, seen(st)

        rest = jax.lax.scan(body, st, acts)[1]
        return [jnp.concatenate([f[None], r]) for f, r in zip(seen(st), rest)]  # [T + 1, ...]: the reset first

    return [np.asarray(x) for x in jax.jit(jax.vmap(one))(keys)]


@pytest.fixture(scope="module")
def fov():
    return _run("fov")


def test_a_perfect_detector_without_memory_is_the_fov_tier(fov):
    xy, valid, true, vis, _ = _run("noisy", NoisyObsConfig(position_std_m=0.0, heading_std_rad=0.0, detect_prob=1.0,
                                                           track_steps=0))
    np.testing.assert_array_equal(valid, fov[1])
    np.testing.assert_array_equal(vis, fov[3])
    np.testing.assert_array_equal(true, fov[2])  # the tracker's draws leave the episode alone
    assert valid.any() and (~valid).any()
    np.testing.assert_array_equal(xy[valid], true[valid])


def test_detections_have_their_rate_and_noise_and_tracks_hold_them_for_track_steps():
    """One noisy run (detect_prob 0.7, position noise 0.1 m, tracks kept K = 3 steps): a fresh
    detection is a step whose observed position is not the one held from the step before (noise
    makes every detection a new position); detections happen only in view, at rate 0.7 of the
    in-view steps, with N(0, 0.1^2) errors; a track is observed exactly while its last detection
    is at most K steps old, holding that detection's position."""
    K = 3
    xy, valid, true, vis, live = _run("noisy", NoisyObsConfig(position_std_m=0.1, heading_std_rad=0.0, detect_prob=0.7,
                                                              track_steps=K))
    E, T1, N = valid.shape
    held_prev = np.zeros_like(valid)
    held_prev[:, 1:] = valid[:, :-1] & valid[:, 1:] & (xy[:, 1:] == xy[:, :-1]).all(-1)
    fresh = valid & ~held_prev
    run = live.copy()  # the steps of running episodes (a finished one's later steps repeat its last)
    assert not (fresh & ~vis & run).any()  # only humans in view are detected
    n_vis = (vis & run).sum()
    assert n_vis > 100
    rate = (fresh & vis & run).sum() / n_vis
    assert abs(rate - 0.7) < 4 * np.sqrt(0.7 * 0.3 / n_vis), rate
    err = (xy - true)[fresh & run].ravel()  # within 4 standard errors of the std and the mean
    assert abs(err.std() - 0.1) < 4 * 0.1 / np.sqrt(2 * err.size) and abs(err.mean()) < 4 * 0.1 / np.sqrt(err.size)
    held = 0
    for e in range(E):
        for i in range(N):
            last = None  # step of the last detection
            for t in range(T1):
                if not run[e, t, i]:
                    break
                if fresh[e, t, i]:
                    last = t
                want = last is not None and t - last <= K
                assert valid[e, t, i] == want, (e, i, t)
                if want:
                    np.testing.assert_array_equal(xy[e, t, i], xy[e, last, i])
                    held += t > last
    assert held > 5  # tracks outlived their detections


def test_a_detector_that_never_fires_observes_nobody():
    none = _run("noisy", NoisyObsConfig(detect_prob=0.0))
    assert not none[1].any()
