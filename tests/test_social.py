"""The social metrics (docs/metrics.md) on hand-built steps and episodes with known values: the
simulator's per-step counts (``SocialNavEnv._tally``) and the per-episode values read from them
(``envs.metrics.social_metrics``)."""

import math
from types import SimpleNamespace as NS

import jax.numpy as jnp
import numpy as np
import pytest

from envs.config import EnvConfig, MetricsConfig, RobotConfig
from envs.env import FORWARD, LEFT, STOP, SocialNavEnv, Tally
from envs.humans import HumanState
from envs.metrics import COLLIDERS, OUTCOMES, social_metrics

RES = 0.05
TURN = math.radians(RobotConfig().turn_deg)
DISK = SocialNavEnv(EnvConfig())  # the robot's disk (0.25 m), humans 0.3 m: bodies touch at 0.55 m
CAPSULE = SocialNavEnv(EnvConfig(robot=RobotConfig(body_length_m=1.1)))


def _humans(xy):
    xy = jnp.asarray(xy, jnp.float32).reshape(-1, 2)
    n = xy.shape[0]
    z = jnp.zeros(n, jnp.int32)
    return HumanState(xy=xy, heading=jnp.zeros(n), target=z, stand=z, waited=z, finished=jnp.zeros(n, bool),
                      present=jnp.ones(n, bool))


def _episode(n, clear=1.2, goal_cells=None):
    """40 x 40 cells: clearance ``clear`` everywhere (or an array); the goal's field falls by a cell per
    cell along x toward x = 0 (``goal_cells`` to override)."""
    field = jnp.tile(jnp.arange(40, dtype=jnp.float32), (40, 1)) if goal_cells is None else goal_cells
    return NS(human_valid=jnp.ones(n, bool), goal_field=field, clear_m=jnp.broadcast_to(jnp.float32(clear), (40, 40)))


def _tally(**kw):
    base = dict(start_overlap=jnp.bool_(False), best_goal_m=jnp.float32(np.inf), progress_t=jnp.int32(0),
                min_ttc=jnp.float32(50.0), inner_steps=jnp.int32(0), outer_steps=jnp.int32(0),
                min_wall_m=jnp.float32(1.2), turning_rad=jnp.float32(0.0), turns=jnp.int32(0),
                freeze_steps=jnp.int32(0), collider=jnp.int32(0))
    return Tally(**{**base, **kw})


def _step(env, pose0, humans0, pose1, humans1, action, ep=None, t=1, tally=None, collided=None):
    """One step's counts, ``pose`` (x, y, heading) and humans before and after."""
    h0, h1 = _humans(humans0), _humans(humans1)
    ep = _episode(h0.xy.shape[0]) if ep is None else ep
    p0, p1 = jnp.asarray(pose0, jnp.float32), jnp.asarray(pose1, jnp.float32)
    sim = NS(tally=_tally() if tally is None else tally, ep=ep, humans=h0, pose=p0)
    moved = jnp.linalg.norm(p1[:2] - p0[:2])
    if collided is None:
        collided = env.body_gap(p1, h1, ep) < 0.55
    return env._tally(sim, jnp.int32(action), p1, h1, moved, jnp.bool_(collided), jnp.int32(t))


def test_a_robot_turning_beside_a_standing_human_counts_personal_space_freezing_and_turning():
    # a human 1.2 m away (0.65 m body to body); three turns in place
    ty = _tally()
    for k in range(3):
        ty = _step(DISK, (1.0, 1.0, k * TURN), [2.2, 1.0], (1.0, 1.0, (k + 1) * TURN), [2.2, 1.0], LEFT, t=k + 1,
                   tally=ty)
    assert (int(ty.outer_steps), int(ty.inner_steps), int(ty.freeze_steps), int(ty.turns)) == (3, 0, 3, 3)
    assert float(ty.turning_rad) == pytest.approx(3 * TURN, rel=1e-6)
    assert float(ty.min_ttc) == 50.0 and int(ty.collider) == 0  # nobody moves: no time-to-collision
    # 0.95 m body to body (1.5 m apart): personal space, not intimate; 0.45 m (1.0 m apart): both
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.5, 1.0], (1.0, 1.0, TURN), [2.5, 1.0], LEFT)
    assert (int(ty.outer_steps), int(ty.inner_steps), int(ty.freeze_steps)) == (1, 0, 1)
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.0, 1.0], (1.0, 1.0, TURN), [2.0, 1.0], LEFT)
    assert (int(ty.outer_steps), int(ty.inner_steps), int(ty.freeze_steps)) == (1, 1, 1)
    # 0.52 m body to body: personal space only (the intimate threshold is 0.5 m, strict)
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.07, 1.0], (1.0, 1.0, TURN), [2.07, 1.0], LEFT)
    assert (int(ty.outer_steps), int(ty.inner_steps)) == (1, 0)
    # a turn across the heading's wrap at +-pi is one turn step, not 2 pi less one
    ty = _step(DISK, (1.0, 1.0, math.pi - 0.1), [3.0, 3.0], (1.0, 1.0, -math.pi - 0.1 + TURN), [3.0, 3.0], LEFT)
    assert float(ty.turning_rad) == pytest.approx(TURN, rel=1e-5)
    # 1.05 m body to body: none of them; a step that moves is never freezing
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.6, 1.0], (1.0, 1.0, TURN), [2.6, 1.0], LEFT)
    assert (int(ty.outer_steps), int(ty.inner_steps), int(ty.freeze_steps)) == (0, 0, 0)
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.2, 1.0], (1.05, 1.0, 0.0), [2.2, 1.0], FORWARD)
    assert (int(ty.outer_steps), int(ty.freeze_steps), int(ty.turns)) == (1, 0, 0)
    # the thresholds are settings
    wide = SocialNavEnv(EnvConfig(metrics=MetricsConfig(space_inner_m=0.7, space_outer_m=2.0, freeze_m=0.3)))
    ty = _step(wide, (1.0, 1.0, 0.0), [2.2, 1.0], (1.0, 1.0, TURN), [2.2, 1.0], LEFT)
    assert (int(ty.outer_steps), int(ty.inner_steps), int(ty.freeze_steps)) == (1, 1, 0)


def test_time_to_collision_is_the_closed_form_of_constant_velocities():
    # the robot steps 0.2 m toward a standing human: 0.8 m apart, closing 0.2 m a step, touching at
    # 0.55 m: (0.8 - 0.55) / 0.2 = 1.25 steps
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.0, 1.0], (1.2, 1.0, 0.0), [2.0, 1.0], FORWARD)
    assert float(ty.min_ttc) == pytest.approx(1.25, rel=1e-5)
    # a human walking +y at 0.1 m a step past a standing robot at (1, 1): its line 1 m off the robot
    # never comes within 0.55 m (no time-to-collision); 0.3 m off, it does, at the closed form
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.0, -0.1], (1.0, 1.0, 0.0), [2.0, 0.0], LEFT)
    assert float(ty.min_ttc) == 50.0
    ty = _step(DISK, (1.0, 1.0, 0.0), [1.3, -0.1], (1.0, 1.0, 0.0), [1.3, 0.0], LEFT)
    want = 10.0 - 10.0 * math.sqrt(0.55 ** 2 - 0.3 ** 2)  # |(0.3, -1 + 0.1 t)| = 0.55
    assert float(ty.min_ttc) == pytest.approx(want, rel=1e-4)
    # moving apart: none; capped at the setting; already within reach: 0; the smallest over steps
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.0, 1.0], (0.8, 1.0, 0.0), [2.1, 1.0], FORWARD)
    assert float(ty.min_ttc) == 50.0
    near = SocialNavEnv(EnvConfig(metrics=MetricsConfig(ttc_cap_steps=1.0)))
    ty = _step(near, (1.0, 1.0, 0.0), [2.0, 1.0], (1.2, 1.0, 0.0), [2.0, 1.0], FORWARD)
    assert float(ty.min_ttc) == 1.0
    ty = _step(DISK, (1.0, 1.0, 0.0), [1.7, 1.0], (1.2, 1.0, 0.0), [1.7, 1.0], FORWARD, collided=True)
    assert float(ty.min_ttc) == 0.0
    ty = _step(DISK, (1.0, 1.0, 0.0), [2.0, 1.0], (1.2, 1.0, 0.0), [2.0, 1.0], FORWARD, tally=_tally(min_ttc=0.5))
    assert float(ty.min_ttc) == 0.5


@pytest.mark.parametrize("case,want", [
    # the robot steps into a standing human
    (((1.0, 1.0, 0.0), [1.8, 1.0], (1.3, 1.0, 0.0), [1.8, 1.0], FORWARD), "robot"),
    # a human walks into a robot turning in place
    (((1.0, 1.0, 0.0), [1.6, 1.0], (1.0, 1.0, TURN), [1.5, 1.0], LEFT), "human"),
    # each alone stays clear (0.6 m), together they touch (0.5 m)
    (((1.0, 1.0, 0.0), [1.7, 1.0], (1.1, 1.0, 0.0), [1.6, 1.0], FORWARD), "both"),
    # each alone would touch
    (((1.0, 1.0, 0.0), [1.6, 1.0], (1.1, 1.0, 0.0), [1.5, 1.0], FORWARD), "both"),
])
def test_who_closed_the_gap_at_a_collision(case, want):
    ty = _step(DISK, *case)
    assert COLLIDERS[int(ty.collider)] == want
    # without a collision nobody is named; a start inside the footprint is the start's
    ty = _step(DISK, *case, collided=False)
    assert int(ty.collider) == 0
    ty = _step(DISK, *case, tally=_tally(start_overlap=jnp.bool_(True)))
    assert COLLIDERS[int(ty.collider)] == "start"


def test_distances_between_bodies_use_the_capsule_when_the_robot_has_one():
    # a human 1.2 m straight ahead: 0.65 m body to body for the 0.25 m disk, 0.35 m for the 1.1 m
    # capsule (its axis reaches 0.3 m ahead of the centre)
    args = ((1.0, 1.0, 0.0), [2.2, 1.0], (1.0, 1.0, 0.0), [2.2, 1.0], LEFT)
    d, c = _step(DISK, *args, collided=False), _step(CAPSULE, *args, collided=False)
    assert (int(d.inner_steps), int(c.inner_steps)) == (0, 1)
    assert (int(d.outer_steps), int(c.outer_steps)) == (1, 1)
    # beside the centre, the capsule is as wide as the disk: 0.45 m body to body for both
    side = ((1.0, 1.0, 0.0), [1.0, 2.0], (1.0, 1.0, 0.0), [1.0, 2.0], LEFT)
    d, c = _step(DISK, *side, collided=False), _step(CAPSULE, *side, collided=False)
    assert (int(d.inner_steps), int(c.inner_steps)) == (1, 1)


def test_progress_toward_the_goal_and_the_closest_wall():
    ep = _episode(1, clear=jnp.asarray(np.full((40, 40), 1.2, np.float32)).at[20, 25].set(0.3))
    # the goal's field is x / res cells: at x = 1.5 m, 1.5 m to go
    ty = _tally(best_goal_m=jnp.float32(1.5), progress_t=jnp.int32(3))
    ty = _step(DISK, (1.5, 1.0, 0.0), [0.2, 0.2], (1.45, 1.0, 0.0), [0.2, 0.2], FORWARD, ep=ep, t=4, tally=ty)
    assert (float(ty.best_goal_m), int(ty.progress_t)) == (1.5, 3)  # 5 cm: less than stuck_m (10 cm)
    ty = _step(DISK, (1.45, 1.0, 0.0), [0.2, 0.2], (1.35, 1.0, 0.0), [0.2, 0.2], FORWARD, ep=ep, t=5, tally=ty)
    assert float(ty.best_goal_m) == pytest.approx(1.35, abs=1e-6) and int(ty.progress_t) == 5  # 15 cm in all
    ty = _step(DISK, (1.35, 1.0, 0.0), [0.2, 0.2], (1.6, 1.0, 0.0), [0.2, 0.2], FORWARD, ep=ep, t=6, tally=ty)
    assert float(ty.best_goal_m) == pytest.approx(1.35, abs=1e-6) and int(ty.progress_t) == 5  # further away
    # the clearance of the cell under the robot's centre, the smallest over the steps
    assert float(ty.min_wall_m) == pytest.approx(1.2)
    ty = _step(DISK, (1.2, 1.0, 0.0), [0.2, 0.2], (1.25, 1.0, 0.0), [0.2, 0.2], FORWARD, ep=ep, t=7, tally=ty)
    assert float(ty.min_wall_m) == pytest.approx(0.3)
    ty = _step(DISK, (1.25, 1.0, 0.0), [0.2, 0.2], (1.5, 1.0, 0.0), [0.2, 0.2], FORWARD, ep=ep, t=8, tally=ty)
    assert float(ty.min_wall_m) == pytest.approx(0.3)
    # a cell cut off from the goal (the inflated map) is no progress
    cut = _episode(1, goal_cells=jnp.full((40, 40), 1e6, jnp.float32))
    ty = _step(DISK, (1.5, 1.0, 0.0), [0.2, 0.2], (1.0, 1.0, 0.0), [0.2, 0.2], FORWARD, ep=cut, t=9,
               tally=_tally(best_goal_m=jnp.float32(2.0), progress_t=jnp.int32(1)))
    assert (float(ty.best_goal_m), int(ty.progress_t)) == (2.0, 1)


def _ends(**kw):
    """social_metrics of four episodes: a success, a collision at step 1, a stop short of the
    goal, a time-out, given each one's counts (``kw`` overrides)."""
    n = 5
    social = {"stopped": np.array([1, 0, 1, 0, 0], bool), "start_overlap": np.zeros(n, bool),
              "progress_t": np.array([30, 0, 10, 499, 350]), "min_ttc": np.array([50.0, 0.0, 3.0, 7.5, 50.0]),
              "inner_steps": np.array([0, 1, 4, 2, 0]), "outer_steps": np.array([2, 1, 9, 8, 0]),
              "min_wall_m": np.array([0.4, 0.5, 0.3, 0.2, 1.2]), "turning_rad": np.array([1.0, 0.0, 2.0, 3.0, 0.0]),
              "turns": np.array([4, 0, 8, 12, 0]), "freeze_steps": np.array([1, 0, 3, 5, 0]),
              "collider": np.array([0, 2, 0, 0, 0])}
    social.update(kw)
    _ends.social = social
    return social_metrics(success=np.array([1, 0, 0, 0, 0], bool), collided=np.array([0, 1, 0, 0, 0], bool),
                          steps=np.array([40, 1, 60, 500, 500]), path_m=np.array([5.0, 0.0, 2.0, 8.0, 0.1]),
                          social=social, cfg=EnvConfig())


def test_each_episode_ends_in_one_named_outcome():
    m = _ends()
    # the last: a time-out whose last progress came 150 steps before the limit (>= 100): stuck
    assert [OUTCOMES[int(o)] for o in m["outcome"]] == ["success", "collision", "stopped_short", "timeout", "stuck"]
    np.testing.assert_array_equal(m["Timeout"], [0, 0, 0, 1, 0])
    np.testing.assert_array_equal(m["Stuck"], [0, 0, 0, 0, 1])
    np.testing.assert_array_equal(m["Stopped_short"], [0, 0, 1, 0, 0])
    np.testing.assert_array_equal(m["time_to_goal_steps"], [40, np.inf, np.inf, np.inf, np.inf])
    np.testing.assert_array_equal(m["collision_at_start"], [0, 1, 0, 0, 0])  # the collision came on step 1
    np.testing.assert_array_equal(m["collision_by"], [0, 2, 0, 0, 0])
    # turns per metre: of the path, at least one forward step's length (0.208 m)
    np.testing.assert_allclose(m["turns_per_m"], [4 / 5.0, 0.0, 8 / 2.0, 12 / 8.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(m["min_ttc_steps"], [50.0, 0.0, 3.0, 7.5, 50.0])
    # a stop long after the last progress is a stop, not stuck; a collision on step 2 is not at the start
    late = social_metrics(success=np.zeros(2, bool), collided=np.array([0, 1], bool), steps=np.array([300, 2]),
                          path_m=np.ones(2), social={**{k: np.asarray(v)[:2] for k, v in _ends.social.items()},
                                                     "stopped": np.array([1, 0], bool),
                                                     "progress_t": np.array([50, 0])}, cfg=EnvConfig())
    assert [OUTCOMES[int(o)] for o in late["outcome"]] == ["stopped_short", "collision"]
    np.testing.assert_array_equal(late["collision_at_start"], [0, 0])
    # a start inside the footprint is marked whatever follows
    m = _ends(start_overlap=np.array([0, 0, 1, 0, 0], bool))
    np.testing.assert_array_equal(m["collision_at_start"], [0, 1, 1, 0, 0])
    # the stuck threshold is a setting: the last episode's 150 steps are under 200
    one = {"stopped": np.zeros(1, bool), "start_overlap": np.zeros(1, bool), "progress_t": np.array([350]),
           "min_ttc": np.array([50.0]), "inner_steps": np.zeros(1), "outer_steps": np.zeros(1),
           "min_wall_m": np.array([1.2]), "turning_rad": np.zeros(1), "turns": np.array([3]),
           "freeze_steps": np.zeros(1), "collider": np.zeros(1)}
    m2 = social_metrics(success=np.zeros(1, bool), collided=np.zeros(1, bool), steps=np.array([500]),
                        path_m=np.array([0.0]), social=one, cfg=EnvConfig(metrics=MetricsConfig(stuck_steps=200)))
    assert OUTCOMES[int(m2["outcome"][0])] == "timeout"
    assert float(m2["turns_per_m"][0]) == pytest.approx(3 / 0.208, rel=1e-6)  # no path: per one step's length
