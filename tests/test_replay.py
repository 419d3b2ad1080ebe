"""Replayed crowds (``--scenario ethucy:DIR``): the recording's pedestrians move through the simulator
exactly as recorded (interpolated to its step), are present only while recorded, and the commands run."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import ethucy
from envs.config import preset
from envs.env import FORWARD, SocialNavEnv
from tests.programs import jitted


@pytest.fixture(scope="module")
def replay_env(tmp_path_factory):
    d = tmp_path_factory.mktemp("tracks")
    rows = []
    for i in range(200):  # ped 1 walks +x at 0.5 m per frame (1.25 m/s) during frames 0..199
        rows.append((10 * i, 1, 1.0 + 0.05 * i, 2.0))
    for i in range(40, 120):  # ped 2 walks +y at 0.2 m per frame during frames 40..119, then leaves
        rows.append((10 * i, 2, 6.0, 1.0 + 0.02 * i))
    rows += [(0, 3, 0.0, 0.0), (10 * 199, 3, 11.0, 4.0)]  # ped 3: two corners of the area, twice only
    (d / "t.txt").write_text("".join(f"{f}\t{p}\t{x}\t{y}\n" for f, p, x, y in sorted(rows)))
    cfg = preset("socialnav_map", scenario=f"ethucy:{d}")
    cfg = dataclasses.replace(cfg, max_steps=60, humans=dataclasses.replace(cfg.humans, max_humans=3, min_humans=0))
    return SocialNavEnv(cfg), d


def test_the_area_is_the_tracks_bounding_box_with_walls(replay_env):
    env, _ = replay_env
    assert env.cfg.scene.size_m == pytest.approx(11.0 + 2 * 1.0)  # x span 11 m plus 1 m each side
    occ = np.asarray(env.fixed_heights) > 0
    assert occ[:2].all() and occ[:, -2:].all() and not occ[2:-2, 2:-2].any()


def test_pedestrians_move_as_recorded_interpolated_to_the_step(replay_env):
    env, _ = replay_env
    fps = env.frames_per_step
    assert fps == pytest.approx(ethucy.sim_step_s(env.cfg.humans.step_m) / 0.4)
    seen = {"x": 0, "y": 0}
    for k in range(8):
        ep = jitted(env, "reset")(jax.random.PRNGKey(k)).pipeline_state.ep
        xy, on, valid = np.asarray(ep.replay_xy), np.asarray(ep.replay_on), np.asarray(ep.human_valid)
        assert 1 <= valid.sum() <= 3  # ped 1 is recorded throughout; the others only when in the span
        assert not (on & ~valid[None]).any()
        for n in range(3):
            steps = np.nonzero(on[:, n])[0]
            if len(steps) < 2:
                continue
            p = xy[steps, n]
            moved = p - p[0]
            if np.ptp(p[:, 0]) > 0.1:  # ped 1: +x at 0.05 m per frame, straight
                seen["x"] += 1
                np.testing.assert_allclose(moved[:, 0], (steps - steps[0]) * fps * 0.05, atol=1e-4)
                np.testing.assert_allclose(p[:, 1], 2.0 + 1.0, atol=1e-5)  # shifted by the 1 m margin
            elif np.ptp(p[:, 1]) > 0.01:  # ped 2: +y at 0.02 m per frame, present frames 40..119 only
                seen["y"] += 1
                np.testing.assert_allclose(moved[:, 1], (steps - steps[0]) * fps * 0.02, atol=1e-4)
                y_rec = p[:, 1] - 1.0  # recorded y
                assert y_rec.min() >= 1.0 + 0.02 * 40 - 1e-4 and y_rec.max() <= 1.0 + 0.02 * 119 + 1e-4
        # ped 3 is recorded on two frames 199 apart: never present (no two consecutive frames)
        assert not (on & (np.abs(xy[..., 0] - 1.0) < 1e-6) & (np.abs(xy[..., 1] - 1.0) < 1e-6)).any()
    assert seen["x"] == 8 and seen["y"] >= 1

def test_absent_pedestrians_are_not_observed_and_cannot_be_hit(replay_env):
    env, _ = replay_env
    s = jitted(env, "reset")(jax.random.PRNGKey(0))
    step = jitted(env, "step")
    for _ in range(20):
        sim = s.pipeline_state
        np.testing.assert_array_equal(np.asarray(s.obs["humans_valid"]),
                                      np.asarray(sim.ep.human_valid & sim.humans.present))
        # the humans stand where the table says at this step
        t = int(sim.t)
        np.testing.assert_allclose(np.asarray(sim.humans.xy), np.asarray(sim.ep.replay_xy[t]), atol=1e-6)
        s = step(s, jnp.int32(FORWARD))
    # a pedestrian put on the robot collides while present, not while absent
    sim = s.pipeline_state
    ep = sim.ep.replace(human_valid=jnp.array([True, False, False]))
    on_robot = sim.humans.replace(xy=sim.humans.xy.at[0].set(sim.pose[:2]))
    assert float(env.human_distance(sim.pose[:2], on_robot.replace(present=jnp.array([True, False, False])), ep)) == 0.0
    assert float(env.human_distance(sim.pose[:2], on_robot.replace(present=jnp.zeros(3, bool)), ep)) == np.inf


def test_evaluate_runs_on_a_replayed_crowd(tmp_path):
    from experiments.cli import main

    out = tmp_path / "r"
    assert main(["evaluate", "--methods", "astar", "--episodes", "2", "--scenario",
                 f"ethucy:{ethucy.DATA_DIR}/zara1", "--out", str(out), "--save-episodes"]) == 0
    r = json.loads((out / "results.json").read_text())
    assert r["scenario"]["config"]["scene"]["scenario"] == "ethucy"
    assert "NaN" not in (out / "results.json").read_text()
    ep = np.load(out / "episodes-astar.npz")
    pres, valid = ep["human_present"], ep["human_valid"]
    assert pres.shape == ep["humans"].shape[:3] and pres.shape[2] == 16
    assert not (pres & ~valid[:, None]).any()  # only the episode's pedestrians are ever present
    assert pres[:, 0].sum() >= 1  # someone is in the plaza at the start
    assert main(["evaluate", "--methods", "astar", "--scenario", "ethucy:/nonexistent", "--out", str(out)]) == 2
    assert main(["evaluate", "--methods", "astar", "--scenario", f"ethucy:{ethucy.DATA_DIR}", "--out", str(out)]) == 2
