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


def test_tracks_hold_the_last_detection_for_track_steps_then_end(fov):
    K = 3
    xy, valid, true, vis, live = _run("noisy", NoisyObsConfig(position_std_m=0.0, heading_std_rad=0.0,
                                                              detect_prob=1.0, track_steps=K))
    held = 0
    for e in range(valid.shape[0]):
        for i in range(valid.shape[2]):
            last = None  # step of the last detection
            for t in range(T + 1):
                if not live[e, t, i]:  # the episode ended
                    break
                if vis[e, t, i]:
                    last = t
                want = last is not None and t - last <= K
                assert valid[e, t, i] == want, (e, i, t)
                if want:
                    np.testing.assert_array_equal(xy[e, t, i], true[e, last, i])
                    held += t > last
    assert held > 5  # tracks outlived their detections


def test_detection_probability_and_position_noise_have_their_rates():
    xy, valid, true, vis, live = _run("noisy", NoisyObsConfig(position_std_m=0.1, heading_std_rad=0.0, detect_prob=0.7,
                                                              track_steps=0))
    valid, vis = valid & live, vis & live  # the steps of running episodes: each a fresh draw
    assert vis.sum() > 100
    rate = valid.sum() / vis.sum()  # detected, of those in view
    assert abs(rate - 0.7) < 4 * np.sqrt(0.7 * 0.3 / vis.sum()) and not (valid & ~vis).any()
    err = (xy - true)[valid].ravel()  # within 4 standard errors of the std and the mean
    assert abs(err.std() - 0.1) < 4 * 0.1 / np.sqrt(2 * err.size) and abs(err.mean()) < 4 * 0.1 / np.sqrt(err.size)
    none = _run("noisy", NoisyObsConfig(detect_prob=0.0))
    assert not none[1].any()
