"""sncore.config: the method's configuration, checked without compiling anything.

The ranges are the contract the CLI's one-line errors state (``--set``, presets); the defaults
are the paper's and the released program's values (the shared method notes, docs/design.md's
departures table); the derived sizes are checked against closed-form geometry."""

import math

import numpy as np
import pytest

from envs.config import CameraConfig, EnvConfig, RobotConfig, SceneConfig
from sncore.config import MAX_MAP_CELLS, Hyper, PolicyConfig, map_cells_for, parse_set, parse_set_values

# field: (lowest allowed, highest allowed) for PolicyConfig() as built by default (window 192,
# map 512, history 10): the bounds that refer to other fields are written out for these defaults
POLICY_RANGES = {
    "map_cells": (32, MAX_MAP_CELLS), "resolution_m": (0.01, 0.5), "recentre_every": (1, 1000),
    "history": (2, 100), "horizon": (1, 100), "max_humans": (0, 64), "max_disk_cells": (1, 40),
    "max_dilation_cells": (0, 20), "z_min_m": (0.0, 3.0), "lost_steps": (0, 10000),
    "robot_turn_deg": (1.0, 90.0), "max_steps": (1, 100000), "robot_forward_m": (0.01, 1.0),
}
# Hyper fields against PolicyConfig(): disks up to max_disk_cells (10) x 0.05 m, dilations up to
# max_dilation_cells (6), the velocity window up to history - 1 (9)
HYPER_RANGES = {
    "r_human": (0.0, 0.5), "pred_width": (0.0, 0.5), "alpha": (0.0, 1.0), "w_base": (0.0, 1.0),
    "t_decay": (0.0, 1000.0), "d_step": (0.0, 1.0), "fusion_points": (0.0, 100.0),
    "around_cost": (0.0, 100.0), "dilation": (0.0, 6), "goal_dilation": (0.0, 6),
    "v_lag_decay": (0.0, 1.0), "v_scale": (0.0, 3.0), "v_damping": (0.0, 1.0), "safe_m": (0.0, 5.0),
    "safety_steps": (0.0, 100.0), "safe_min_speed": (0.0, 1.0), "safe_window": (1.0, 9),
}


def _outside(lo, hi, integer):
    step = 1 if integer else 1e-3 * max(1.0, abs(hi - lo))
    return lo - step, hi + step


@pytest.mark.parametrize("field", sorted(POLICY_RANGES))
def test_policy_config_accepts_its_range_and_refuses_beyond_it_by_name(field):
    lo, hi = POLICY_RANGES[field]
    integer = isinstance(getattr(PolicyConfig(), field), int)
    extra = {"window_cells": 16, "ring_outer_cells": 5.0} if field == "map_cells" else {}
    for v in (lo, hi):
        assert getattr(PolicyConfig(**{field: v}, **extra), field) == v
    for v in _outside(lo, hi, integer):
        with pytest.raises(ValueError, match=rf"^{field} must be in \[{lo}, {hi}\]; got"):
            PolicyConfig(**{field: v}, **extra)


def test_policy_config_bounds_that_refer_to_other_fields():
    # the window inside the map, the depth range ordered, the goal ring inside the window's half
    PolicyConfig(map_cells=64, window_cells=64, ring_outer_cells=5.0)
    with pytest.raises(ValueError, match=r"^window_cells must be in \[16, 64\]; got 65"):
        PolicyConfig(map_cells=64, window_cells=65)
    with pytest.raises(ValueError, match=r"^window_cells must be in \[16, 64\]; got 15"):
        PolicyConfig(map_cells=64, window_cells=15)
    PolicyConfig(depth_min_m=5.0, depth_max_m=5.0)
    with pytest.raises(ValueError, match=r"^depth_min_m must be in \[0.0, 5.0\]"):
        PolicyConfig(depth_min_m=5.01)
    with pytest.raises(ValueError, match=r"^depth_min_m must be in"):
        PolicyConfig(depth_min_m=-0.01)
    PolicyConfig(ring_inner_cells=5.0, ring_outer_cells=5.0)
    with pytest.raises(ValueError, match=r"^ring_inner_cells must be in \[1.0, 5.0\]"):
        PolicyConfig(ring_inner_cells=5.5)
    with pytest.raises(ValueError, match=r"^ring_inner_cells must be in"):
        PolicyConfig(ring_inner_cells=0.9)
    PolicyConfig(window_cells=32, ring_outer_cells=15.0)  # 32 / 2 - 1
    with pytest.raises(ValueError, match=r"^ring_outer_cells must be in \[4.0, 15.0\]"):
        PolicyConfig(window_cells=32, ring_outer_cells=15.5)


@pytest.mark.parametrize("field", sorted(HYPER_RANGES))
def test_hyper_accepts_its_range_and_refuses_beyond_it_by_name(field):
    lo, hi = HYPER_RANGES[field]
    cfg = PolicyConfig()
    for v in (lo, hi):
        Hyper(**{field: v}).validate(cfg)
    for v in (*_outside(lo, hi, False), float("nan")):
        with pytest.raises(ValueError, match=rf"^{field} must be in \[{lo}, {hi}\]; got"):
            Hyper(**{field: v}).validate(cfg)


def test_hyper_bounds_follow_the_policy_shapes():
    # the disk radius is bounded by what the stamp's offset table holds, in metres
    cfg = PolicyConfig(max_disk_cells=4, resolution_m=0.1, max_dilation_cells=2, history=4)
    Hyper(r_human=0.4, pred_width=0.4, dilation=2.0, goal_dilation=2.0, safe_window=3.0).validate(cfg)
    fit = dict(dilation=2.0)  # the default 3 cells would fail first
    for field, v, rng in [("r_human", 0.41, r"\[0.0, 0.4\]"), ("pred_width", 0.41, r"\[0.0, 0.4\]"),
                          ("dilation", 2.1, r"\[0.0, 2\]"), ("goal_dilation", 2.1, r"\[0.0, 2\]"),
                          ("safe_window", 3.1, r"\[1.0, 3\]")]:
        with pytest.raises(ValueError, match=rf"^{field} must be in {rng}"):
            Hyper(**{**fit, field: v}).validate(cfg)
    # pred_decay: -1 means "t_decay"; otherwise a count of steps
    for v in (-1.0, 0.0, 1000.0):
        Hyper(pred_decay=v, **fit).validate(cfg)
    for v in (-0.5, -2.0, 1000.5):
        with pytest.raises(ValueError, match=r"^pred_decay must be in \[0.0, 1000.0\]"):
            Hyper(pred_decay=v, **fit).validate(cfg)


def test_hyper_defaults_are_the_papers_values_where_it_states_them():
    """Section IV's settings (the method notes): r_human 0.25 m, alpha 0.5, T_decay 5 steps,
    0.05 m a predicted step, prediction width 0.25 m, dilation 3 cells, every stage of Table II
    on; the released w_base 0.1 over the first 3 points where the paper gives none; SocialNav-Map+'s
    additions off (the digests of the committed points pin the rest: test_released)."""
    h = Hyper()
    assert (h.r_human, h.alpha, h.t_decay, h.d_step, h.pred_width, h.dilation) == (0.25, 0.5, 5.0, 0.05, 0.25, 3.0)
    assert (h.w_base, h.fusion_points, h.goal_dilation) == (0.1, 3.0, 2.0)
    assert h.intermediate_goal and h.history_prediction and h.orientation_prediction and h.fusion and h.dynamic_obstacles
    assert not (h.safety or h.velocity_predictor or h.safe_turn_toward)
    c = PolicyConfig()
    assert (c.resolution_m, c.history, c.horizon, c.max_steps) == (0.05, 10, 10, 500)
    assert (c.cam_hfov_deg, c.cam_height_m, c.depth_min_m, c.depth_max_m, c.z_min_m, c.z_max_extra_m) == \
        (79.0, 0.88, 0.5, 5.0, 0.25, 0.5)
    assert (c.ring_inner_cells, c.ring_outer_cells) == (4.0, 5.0)


def test_the_full_turn_give_up_and_the_focal_length():
    # a full turn of the robot's turn step, rounded up: 14.3 degrees -> 25.2 -> 26 steps
    assert PolicyConfig().give_up_steps == 26
    assert PolicyConfig(robot_turn_deg=10.0).give_up_steps == 36  # exactly 36, not 37
    assert PolicyConfig(robot_turn_deg=90.0).give_up_steps == 4
    assert PolicyConfig(lost_steps=7).give_up_steps == 7 and PolicyConfig(lost_steps=1).give_up_steps == 1
    # pinhole: a ray at half the field of view lands on the image's edge, width / 2 from the centre
    for w, fov in [(80, 79.0), (160, 90.0), (33, 60.0)]:
        c = PolicyConfig(cam_width=w, cam_hfov_deg=fov)
        assert c.focal_px * math.tan(math.radians(fov / 2)) == pytest.approx(w / 2, rel=1e-12)
    assert PolicyConfig(cam_width=160, cam_hfov_deg=90.0).focal_px == pytest.approx(80.0)


@pytest.mark.parametrize("scene_m,res,window", [(12.8, 0.05, 192), (6.4, 0.05, 192), (20.0, 0.05, 192),
                                                (3.0, 0.05, 64), (16.0, 0.1, 100), (1.0, 0.05, 16),
                                                # a window larger than the scene's need, either side
                                                # of a multiple of 16 (190 + 2 = 192, 191 + 2 = 193)
                                                (1.0, 0.05, 190), (1.0, 0.05, 191)])
def test_the_map_holds_the_scene_from_any_start_and_is_the_smallest_such(scene_m, res, window):
    m = map_cells_for(scene_m, res, window)
    assert m % 16 == 0
    # the start is the map's centre; the farthest scene point lies a diagonal away, plus a cell of
    # margin either side of the rounding
    reach = math.sqrt(2.0) * scene_m / res
    assert m / 2 >= reach + 2 and m >= window + 2
    # 16 cells fewer would break one of the two
    assert (m - 16) / 2 < math.ceil(reach) + 2 or m - 16 < window + 2


def test_a_map_larger_than_the_limit_is_refused_by_name():
    res = 0.05
    # the largest scene that fits: 2 * (ceil(sqrt 2 s / res) + 2) <= 2048
    ok = (1022 * res) / math.sqrt(2.0)
    assert map_cells_for(ok - 1e-6, res) == MAX_MAP_CELLS
    with pytest.raises(ValueError, match=r"^scene size must be at most 36\.\d m at 0.05 m per cell .* got 36\.\d\d m") as e:
        map_cells_for(ok + res, res)
    # the size the message states does fit
    stated = float(str(e.value).split("at most ")[1].split(" m")[0])
    assert stated <= ok and map_cells_for(stated, res) <= MAX_MAP_CELLS


def test_for_env_copies_the_simulators_camera_robot_and_limits():
    env = EnvConfig(scene=SceneConfig(size_m=8.0), camera=CameraConfig(width=40, height=30, hfov_deg=70.0, height_m=1.2,
                                                                        tilt_deg=-5.0, max_depth_m=4.0),
                    robot=RobotConfig(turn_deg=10.0, forward_m=0.15), max_steps=321)
    c = PolicyConfig.for_env(env)
    assert (c.cam_width, c.cam_height, c.cam_hfov_deg, c.cam_height_m, c.cam_tilt_deg) == (40, 30, 70.0, 1.2, -5.0)
    assert c.depth_max_m == 4.0  # the camera's range where it is under the released 5 m
    assert (c.robot_turn_deg, c.robot_forward_m, c.max_steps) == (10.0, 0.15, 321)
    assert c.resolution_m == env.scene.resolution_m and c.max_humans == env.humans.max_humans
    assert c.window_cells == 192 and c.map_cells == map_cells_for(8.0, env.scene.resolution_m, 192)
    assert PolicyConfig.for_env(env, window_cells=64).map_cells == map_cells_for(8.0, env.scene.resolution_m, 64)
    far = EnvConfig(camera=CameraConfig(max_depth_m=10.0))
    assert PolicyConfig.for_env(far).depth_max_m == 5.0


def test_set_parses_numbers_and_booleans_and_names_what_it_refuses():
    kw = parse_set_values(["r_human=0.3", " alpha =1", "fusion=false", "safety=TRUE", "turn_lock=0",
                           "dynamic_obstacles=1"])
    assert kw == {"r_human": 0.3, "alpha": 1.0, "fusion": False, "safety": True, "turn_lock": False,
                  "dynamic_obstacles": True}
    assert isinstance(kw["alpha"], float)
    assert parse_set_values(None) == {} and parse_set_values([]) == {}
    for items, msg in [(["r_human"], r"^--set expects NAME=VALUE; got 'r_human'"),
                       (["radius=1"], r"^--set: unknown hyperparameter 'radius'; allowed: \["),
                       (["fusion=yes"], r"^--set fusion must be true or false; got 'yes'"),
                       (["alpha=half"], r"^--set alpha must be a number; got 'half'"),
                       (["alpha=0.5=1"], r"^--set alpha must be a number; got '0.5=1'")]:
        with pytest.raises(ValueError, match=msg):
            parse_set_values(items)
    base = Hyper(r_human=0.4)
    h = parse_set(["alpha=0.7"], base)
    assert (float(h.r_human), float(h.alpha)) == (0.4, 0.7)
    assert float(parse_set(["alpha=0.7"]).r_human) == 0.25
    assert np.isclose(float(parse_set([]).alpha), 0.5)


def test_the_default_policy_config_is_the_default_environments_apart_from_the_map_size():
    """The defaults' comment says the camera "must match the simulator's": PolicyConfig() (what
    the tests, notebooks and the Python API build directly) has the default environment's camera,
    robot steps, humans and episode length; only the map edge differs (for_env sizes it from the
    scene: 736 cells for 12.8 m)."""
    import dataclasses

    mine = dataclasses.asdict(PolicyConfig())
    env = dataclasses.asdict(PolicyConfig.for_env(EnvConfig()))
    assert {k for k in mine if mine[k] != env[k]} == {"map_cells"}
    assert (mine["map_cells"], env["map_cells"]) == (512, 736)


def test_configs_are_frozen_and_equal_configs_hash_alike():
    """PolicyConfig is a static argument of every jitted stage (hashed, compared) and Hyper a
    pytree of traced values: neither may change after construction (validation runs once)."""
    import dataclasses

    c = PolicyConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.history = 3
    assert c == PolicyConfig() and hash(c) == hash(PolicyConfig()) and c != PolicyConfig(history=3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        Hyper().r_human = 0.3
