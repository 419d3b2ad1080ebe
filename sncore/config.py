"""SocialNav-Map configuration: static shapes (``PolicyConfig``) and traced hyperparameters (``Hyper``).

Static fields fix array shapes and compile once; ``Hyper`` is a pytree of scalars passed as
traced values, so a sweep over r_human, alpha, ... or the ablation switches never recompiles.
"""

from __future__ import annotations

import dataclasses
import math

import flax.struct

from sncore import camera
from sncore.fields import check_range as _check
from sncore.fields import parse_value, split_assignment


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """Static configuration (shapes, camera). Metres, cells and degrees as named."""

    map_cells: int = 512  # global map edge (cells); ``for_env`` sizes it from the scene (``map_cells_for``)
    resolution_m: float = 0.05
    window_cells: int = 192  # local planning window edge (9.6 m): smaller than the scene; 128 left detours out (no-human SR 94.1 vs 96.1%); the released code: 480
    recentre_every: int = 1  # steps between re-centring the window on the robot (the released code: 10)
    history: int = 10  # positions kept per human for the history predictor
    horizon: int = 10  # predicted steps
    max_humans: int = 6
    max_disk_cells: int = 10  # largest human-disk radius a sweep may ask for (0.5 m)
    max_dilation_cells: int = 6
    # camera (must match the simulator's)
    cam_width: int = camera.WIDTH
    cam_height: int = camera.HEIGHT
    cam_hfov_deg: float = camera.HFOV_DEG
    cam_height_m: float = camera.HEIGHT_M
    cam_tilt_deg: float = camera.TILT_DEG
    depth_min_m: float = 0.5  # usable depth range of the released code
    depth_max_m: float = camera.MAX_DEPTH_M
    z_min_m: float = 0.25  # obstacle height band [z_min, camera height + 0.5]
    z_max_extra_m: float = 0.5
    ring_inner_cells: float = 4.0  # short-term goal ring
    ring_outer_cells: float = 5.0
    stop_m: float = 0.18  # stop when this close to the goal (success needs 0.2 m)
    lost_steps: int = 0  # steps without a path (turning to look) before giving up with stop; 0 = one full turn
    robot_turn_deg: float = 14.3  # the robot's turn step (from the environment): sets a full turn's steps
    max_steps: int = 500  # longest episode (from the environment): the dynamic layer is int16 up to 31,766
    robot_forward_m: float = 0.208  # the robot's forward step (from the environment): the safety layer's candidate move

    def __post_init__(self):
        _check("map_cells", self.map_cells, 32, MAX_MAP_CELLS)
        _check("resolution_m", self.resolution_m, 0.01, 0.5)
        _check("window_cells", self.window_cells, 16, self.map_cells)
        _check("recentre_every", self.recentre_every, 1, 1000)
        _check("history", self.history, 2, 100)
        _check("horizon", self.horizon, 1, 100)
        _check("max_humans", self.max_humans, 0, 64)
        _check("max_disk_cells", self.max_disk_cells, 1, 40)
        _check("max_dilation_cells", self.max_dilation_cells, 0, 20)
        _check("depth_min_m", self.depth_min_m, 0.0, self.depth_max_m)
        _check("z_min_m", self.z_min_m, 0.0, 3.0)
        _check("ring_inner_cells", self.ring_inner_cells, 1.0, self.ring_outer_cells)
        _check("ring_outer_cells", self.ring_outer_cells, self.ring_inner_cells, self.window_cells / 2 - 1)
        _check("lost_steps", self.lost_steps, 0, 10000)
        _check("robot_turn_deg", self.robot_turn_deg, 1.0, 90.0)
        _check("max_steps", self.max_steps, 1, 100000)
        _check("robot_forward_m", self.robot_forward_m, 0.01, 1.0)

    @property
    def give_up_steps(self) -> int:
        """Steps without a path before stopping: ``lost_steps``, or a full turn's worth."""
        return self.lost_steps if self.lost_steps > 0 else int(math.ceil(360.0 / self.robot_turn_deg))

    @property
    def focal_px(self) -> float:
        return 0.5 * self.cam_width / math.tan(math.radians(self.cam_hfov_deg) / 2)

    @staticmethod
    def for_env(env_cfg, **kw) -> "PolicyConfig":
        """A PolicyConfig for an ``envs.config.EnvConfig``: its camera, resolution, humans, the
        robot's turn step, and a global map large enough for any start in the scene."""
        res = env_cfg.scene.resolution_m
        kw.setdefault("window_cells", PolicyConfig.window_cells)
        base = dict(resolution_m=res, max_humans=env_cfg.humans.max_humans,
                    robot_turn_deg=env_cfg.robot.turn_deg, robot_forward_m=env_cfg.robot.forward_m,
                    max_steps=env_cfg.max_steps,
                    map_cells=map_cells_for(env_cfg.scene.size_m, res, kw["window_cells"]))
        base.update(kw)
        return PolicyConfig.for_camera(env_cfg.camera, **base)

    @staticmethod
    def for_camera(cam, **kw) -> "PolicyConfig":
        """A PolicyConfig whose camera fields copy an ``envs.config.CameraConfig``."""
        return PolicyConfig(cam_width=cam.width, cam_height=cam.height, cam_hfov_deg=cam.hfov_deg,
                            cam_height_m=cam.height_m, cam_tilt_deg=cam.tilt_deg,
                            depth_max_m=min(camera.MAX_DEPTH_M, cam.max_depth_m), **kw)


MAX_MAP_CELLS = 2048


def map_cells_for(scene_m: float, res: float, window_cells: int = 192) -> int:
    """Edge (cells, a multiple of 16) of a start-centred map that holds a square scene of edge
    ``scene_m`` whatever the start and heading: the farthest scene point is a diagonal away."""
    half = math.ceil(math.sqrt(2.0) * scene_m / res) + 2
    m = max(2 * half, window_cells + 2)
    m = 16 * math.ceil(m / 16)
    if m > MAX_MAP_CELLS:
        raise ValueError(f"scene size must be at most {MAX_MAP_CELLS * res / (2 * math.sqrt(2)) - 0.2:.1f} m "
                         f"at {res} m per cell (the policy's map would need {m} > {MAX_MAP_CELLS} cells); got {scene_m:.2f} m")
    return m


@flax.struct.dataclass
class Hyper:
    """Traced hyperparameters and ablation switches (paper defaults; Table II switches on)."""

    r_human: float = 0.25  # m, disk around current and predicted human positions
    alpha: float = 0.5  # fusion decay: w_hist_k = w_base * alpha^k (paper's best)
    w_base: float = 0.1  # not given by the paper: the released value (docs/design.md, "Departures")
    t_decay: float = 5.0  # steps a dynamic disk lives
    d_step: float = 0.05  # m per predicted step along the heading (0.5 m over 10 steps)
    pred_width: float = 0.25  # m, disk radius around predicted points
    # Departures from the released code (docs/design.md, "Departures"): each value below is chosen
    # from the paper's text where it speaks, else from the released program, unless measured
    # otherwise; socialnav_map/pre_departures keeps snmap's values from before they were measured.
    fusion_points: float = 3.0  # predicted points blended (k <= fusion_points), later ones orientation only (released; 100: all)
    pred_decay: float = -1.0  # steps a predicted disk lives; -1: t_decay, the paper's T_decay (released: 0, rebuilt every step)
    band_footprint: bool = False  # released footprint: lateral samples -0.15..+0.10 m, weighted, disk(3) / disk(1) cells (the paper: a 0.25 m width)
    around_cost: float = 1.0  # weight of the released "around" cost added to the field near obstacles (0: FMM alone)
    released_clearing: bool = True  # clear cells hit and not within a 3x3 of an obstacle hit (released; False: floor-only cells)
    released_marks: bool = True  # collision marks 2 cells long, width 1 growing by 2 per stuck step up to 5 (released; False: 3 x (3-9))
    dilation: float = 3.0  # cells, robot footprint for the planner
    goal_dilation: float = 2.0  # cells
    intermediate_goal: bool = True
    history_prediction: bool = True
    orientation_prediction: bool = True
    fusion: bool = True
    dynamic_obstacles: bool = True
    # The project's predictor (``prediction.velocity_prediction``) in place of the paper's fusion.
    # Defaults: fitted with optax on ETH/UCY (all three scenes, ``snmap predict-eval``), converted
    # from 0.4 s frames to simulator steps (experiments.predict_eval.decay_per_step).
    velocity_predictor: bool = False
    v_lag_decay: float = 0.966
    v_scale: float = 1.0
    v_damping: float = 0.998
    # SocialNav-Map+ (``sncore.safety``): the next-step safety layer, off in SocialNav-Map
    safety: bool = False
    # (chosen on development seed 100, 256 episodes of the default preset, among (0.8, 5), (0.9, 8),
    # (1.0, 6), (1.0, 8), (1.2, 10): docs/design.md, "SocialNav-Map+")
    safe_m: float = 1.0  # m: the clearance to a human's constant-velocity position below which the layer acts
    safety_steps: float = 6.0  # steps ahead it looks (``PolicyConfig.horizon`` at most: more count as the horizon)
    # m/step: a human observed moving slower is standing and left to the planner (whose map holds
    # it as an obstacle). 0 (the default): every human is judged, so the robot waits while one
    # stands within safe_m of its next step, till the time limit beside one who never moves on;
    # 0.02 (a third of the slowest walker of any preset) ends those waits but gave back most of
    # the collisions avoided (development seeds: docs/design.md, "SocialNav-Map+")
    safe_min_speed: float = 0.0
    # steps the layer's velocity is averaged over (``safety.constant_velocity``; at most
    # ``PolicyConfig.history`` - 1); an even window reads a human stepping back and forth in place
    # (0.07 m each way: two humans head-on in the released avoidance's deadlock) as standing. 1: the last
    # displacement, as the constant-velocity predictor
    safe_window: float = 1.0
    # snmap's no-dithering rule (a departure from the released code, which has none): a turn right
    # after a left turn (or the reverse) keeps the previous direction, and so keeps turning that
    # way until the planner says forward. False: the planner's turn as it comes (released).
    turn_lock: bool = True
    # SocialNav-Map+'s layer, staying in place (a turn, where both turns have the same clearance):
    # True turns toward the planner's target (so a wait keeps the robot aligned with its path);
    # False turns left (the first of the tie), as the layer has since it was written
    safe_turn_toward: bool = False

    def validate(self, cfg: PolicyConfig) -> "Hyper":
        """Range-check concrete values (call outside jit); returns self."""
        _check("r_human", float(self.r_human), 0.0, cfg.max_disk_cells * cfg.resolution_m)
        _check("pred_width", float(self.pred_width), 0.0, cfg.max_disk_cells * cfg.resolution_m)
        _check("alpha", float(self.alpha), 0.0, 1.0)
        _check("w_base", float(self.w_base), 0.0, 1.0)
        _check("t_decay", float(self.t_decay), 0.0, 1000.0)
        _check("d_step", float(self.d_step), 0.0, 1.0)
        _check("fusion_points", float(self.fusion_points), 0.0, 100.0)  # beyond the horizon: every point
        if float(self.pred_decay) != -1.0:
            _check("pred_decay", float(self.pred_decay), 0.0, 1000.0)
        _check("around_cost", float(self.around_cost), 0.0, 100.0)
        _check("dilation", float(self.dilation), 0.0, cfg.max_dilation_cells)
        _check("goal_dilation", float(self.goal_dilation), 0.0, cfg.max_dilation_cells)
        _check("v_lag_decay", float(self.v_lag_decay), 0.0, 1.0)
        _check("v_scale", float(self.v_scale), 0.0, 3.0)
        _check("v_damping", float(self.v_damping), 0.0, 1.0)
        _check("safe_m", float(self.safe_m), 0.0, 5.0)
        _check("safety_steps", float(self.safety_steps), 0.0, 100.0)  # (beyond the horizon: the horizon)
        _check("safe_min_speed", float(self.safe_min_speed), 0.0, 1.0)
        _check("safe_window", float(self.safe_window), 1.0, cfg.history - 1)
        return self


HYPER_FIELDS = {f.name: f.type for f in dataclasses.fields(Hyper)}


def parse_set_values(items) -> dict:
    """``--set name=value`` strings -> {name: typed value}; errors name the field and its kind."""
    kw = {}
    for it in items or []:
        k, v = split_assignment(it, "--set")
        if k not in HYPER_FIELDS:
            raise ValueError(f"--set: unknown hyperparameter {k!r}; allowed: {sorted(HYPER_FIELDS)}")
        kw[k] = parse_value(f"--set {k}", v, HYPER_FIELDS[k])
    return kw


def parse_set(items, base: Hyper | None = None) -> Hyper:
    """Apply ``--set name=value`` strings to a Hyper; errors name the field and its kind."""
    base = Hyper() if base is None else base
    return base.replace(**parse_set_values(items))
