"""Frozen, validated configuration of the simulator. Metres, radians and steps inside."""

from __future__ import annotations

import dataclasses
import math

from sncore import camera
from sncore.fields import check_range, parse_value, split_assignment

__all__ = ["AVOIDANCE", "OBSERVE", "PRESETS", "CameraConfig", "EnvConfig", "HumanConfig", "MetricsConfig",
           "NoisyObsConfig", "RobotConfig", "SceneConfig", "apply_overrides", "check_range", "preset", "scenario_config"]


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """Pinhole depth camera on the robot (defaults: ``sncore.camera``, the released code's camera
    downsampled, which the method assumes too)."""

    width: int = camera.WIDTH  # pixels
    height: int = camera.HEIGHT
    hfov_deg: float = camera.HFOV_DEG
    height_m: float = camera.HEIGHT_M  # camera height above the floor
    tilt_deg: float = camera.TILT_DEG  # downward tilt; nonzero casts one ray per pixel (slower)
    max_depth_m: float = camera.MAX_DEPTH_M
    min_depth_m: float = 0.0
    noise_std_m: float = 0.0  # additive Gaussian noise on valid pixels

    def __post_init__(self):
        check_range("camera.width", self.width, 4, 640)
        check_range("camera.height", self.height, 4, 480)
        check_range("camera.hfov_deg", self.hfov_deg, 10.0, 170.0)
        check_range("camera.height_m", self.height_m, 0.05, 2.4)
        check_range("camera.tilt_deg", self.tilt_deg, -45.0, 60.0)
        check_range("camera.max_depth_m", self.max_depth_m, 0.5, 20.0)
        check_range("camera.min_depth_m", self.min_depth_m, 0.0, self.max_depth_m)
        check_range("camera.noise_std_m", self.noise_std_m, 0.0, 1.0)

    @property
    def focal_px(self) -> float:
        return 0.5 * self.width / math.tan(math.radians(self.hfov_deg) / 2)


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    """Defaults: SocialNav-Map's own evaluation (lin_speed 25, ang_speed 30 at 120 Hz)."""

    radius_m: float = 0.25
    forward_m: float = 0.208
    turn_deg: float = 14.3
    # The human-collision footprint: 0 = the disk of radius_m; L > 2 radius_m = a capsule L long
    # along the heading, radius_m wide each side (the released benchmark's robot is an articulated
    # body about 1.1 m long; its collision is a physics contact)
    body_length_m: float = 0.0

    def __post_init__(self):
        check_range("robot.radius_m", self.radius_m, 0.05, 1.0)
        if self.body_length_m != 0.0:
            check_range("robot.body_length_m", self.body_length_m, 2 * self.radius_m, 3.0)
        check_range("robot.forward_m", self.forward_m, 0.01, 1.0)
        check_range("robot.turn_deg", self.turn_deg, 1.0, 90.0)


ROUTES = ("stand", "loop")
AVOIDANCE = ("block", "repel", "social_force", "orca")


@dataclasses.dataclass(frozen=True)
class HumanConfig:
    """Humans. Defaults: SocialNav-Map's evaluation (Falcon's humans, Habitat 3.0): a step of
    0.0833 m x U(0.8, 1.2) (lin_speed 10 at 120 Hz), start -> waypoint 1 -> waypoint 2 with a
    one-step pause at each, then standing for the rest of the episode; the body turns in place
    at 4.77 deg per step while its heading is more than 0.1 rad off the path, then walks."""

    max_humans: int = 6  # slots; the count per episode scales with free area within [min, max]
    min_humans: int = 2
    fixed_count: int = -1  # >= 0 overrides the area rule (0 = no humans)
    radius_m: float = 0.3
    height_m: float = 1.7
    step_m: float = 0.0833  # base step (m); each human walks step_m x U(speed_lo, speed_hi)
    speed_lo: float = 0.8
    speed_hi: float = 1.2
    waypoints: int = 3  # route points including the start: start -> 1 -> ... -> K-1
    route: str = "stand"  # "stand": stand still after the last waypoint; "loop": back to the start, forever
    stand_min_steps: int = 1  # pause at a waypoint, uniform in [min, max] steps
    stand_max_steps: int = 1
    turn_deg: float = 4.77  # body turn per step while the heading error exceeds turn_tol_rad; 0 = instant
    turn_tol_rad: float = 0.1
    area_per_human_m2: float = 35.0  # calibrated per preset: A* collides in 40-60% of episodes
    on_path_prob: float = 0.3  # chance a waypoint is drawn near the robot's shortest path
    react_to_robot: bool = False  # if True a human waits while the robot is close ahead
    # How humans keep apart. "block": no move into 2 r + 5 cm of anyone, nor toward someone within
    # 0.8 m ahead (bodies never overlap). "repel" (the released benchmark): each walks its path
    # direction plus a push of 8 v exp(-d^2 / 8) away from every human within 2 m in front of it
    # (cos > 0.5), at its own speed; nothing stops two bodies overlapping. "social_force": Helbing
    # and Molnar's social force model (envs/humans.py: published values), the robot one of the
    # agents they see, walls repulsive; a step into a wall or a body is not taken. "orca": ORCA
    # crowds (RVO2 as iGibson builds them, the robot an agent), with the same hard limits.
    avoidance: str = "block"
    # chance an episode starts with human 0 inside the robot's footprint (its centre within 0.2 m
    # of the robot's, so the first step counts a collision); the released benchmark's episodes
    # do this about 7% of the time
    start_in_footprint: float = 0.0
    route_res_m: float = 0.10  # grid of the humans' route fields

    def __post_init__(self):
        check_range("humans.max_humans", self.max_humans, 0, 16)
        check_range("humans.min_humans", self.min_humans, 0, self.max_humans)
        check_range("humans.fixed_count", self.fixed_count, -1, self.max_humans)
        check_range("humans.radius_m", self.radius_m, 0.05, 1.0)
        check_range("humans.height_m", self.height_m, 0.5, 2.5)
        check_range("humans.step_m", self.step_m, 0.0, 1.0)
        check_range("humans.speed_lo", self.speed_lo, 0.0, 3.0)
        check_range("humans.speed_hi", self.speed_hi, self.speed_lo, 3.0)
        check_range("humans.waypoints", self.waypoints, 2, 8)
        if self.route not in ROUTES:
            raise ValueError(f"humans.route must be one of {list(ROUTES)}; got {self.route!r}")
        if self.avoidance not in AVOIDANCE:
            raise ValueError(f"humans.avoidance must be one of {list(AVOIDANCE)}; got {self.avoidance!r}")
        check_range("humans.stand_min_steps", self.stand_min_steps, 0, 200)
        check_range("humans.stand_max_steps", self.stand_max_steps, self.stand_min_steps, 200)
        check_range("humans.turn_deg", self.turn_deg, 0.0, 180.0)
        check_range("humans.turn_tol_rad", self.turn_tol_rad, 0.0, 3.2)
        check_range("humans.area_per_human_m2", self.area_per_human_m2, 1.0, 1000.0)
        check_range("humans.on_path_prob", self.on_path_prob, 0.0, 1.0)
        check_range("humans.route_res_m", self.route_res_m, 0.05, 0.5)
        check_range("humans.start_in_footprint", self.start_in_footprint, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    scenario: str = "apartments"  # or "buildings", or "ethucy" (replayed pedestrians, ``replay_path``)
    size_m: float = 12.8  # square scene edge
    resolution_m: float = 0.05  # metres per cell
    wall_height_m: float = 2.5
    door_m: float = 0.9
    furniture: int = 8  # furniture pieces tried per scene
    geodesic_min_m: float = 3.0  # start-goal geodesic distance range
    geodesic_max_m: float = 10.0
    replay_path: str = ""  # ethucy: the track file (or folder of one) whose pedestrians are replayed

    def __post_init__(self):
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {sorted(SCENARIOS)} (or ethucy:DIR); got {self.scenario!r}")
        if (self.scenario == "ethucy") != bool(self.replay_path):
            raise ValueError("scenario ethucy needs replay_path (a track file or a folder of one), and only it")
        check_range("scene.size_m", self.size_m, 4.0, 40.0)
        check_range("scene.resolution_m", self.resolution_m, 0.02, 0.2)
        check_range("scene.wall_height_m", self.wall_height_m, 1.0, 5.0)
        check_range("scene.door_m", self.door_m, 0.6, 3.0)
        check_range("scene.furniture", self.furniture, 0, 32)
        check_range("scene.geodesic_min_m", self.geodesic_min_m, 0.0, 100.0)
        check_range("scene.geodesic_max_m", self.geodesic_max_m, self.geodesic_min_m, 100.0, lo_open=True)

    @property
    def cells(self) -> int:
        return int(round(self.size_m / self.resolution_m))


SCENARIOS = {"apartments": {}, "buildings": {"size_m": 16.0, "geodesic_max_m": 14.0},
             # an open area the size of the tracks' bounding box, its boundary as walls
             "ethucy": {"furniture": 0, "geodesic_min_m": 3.0, "geodesic_max_m": 12.0}}


OBSERVE = ("oracle", "fov", "noisy")


@dataclasses.dataclass(frozen=True)
class NoisyObsConfig:
    """The ``noisy`` observation tier: a person detector and tracker in place of the oracle.
    Detections come only from humans in view, in range and unoccluded (the ``fov`` tier), each
    step with probability ``detect_prob``; a detection's position carries Gaussian noise; a track
    holds the last detection and ends after ``track_steps`` steps without one."""

    # metres, per axis: about a depth-camera person detector's localisation error at 2-5 m (its
    # depth error grows with range; a tenth of a metre is the order reported for RGB-D trackers)
    position_std_m: float = 0.10
    # radians: a body's heading from one detection is uncertain by tens of degrees
    heading_std_rad: float = 0.2
    # per step and visible person: detectors miss a tenth of people in view in crowded scenes
    detect_prob: float = 0.9
    # steps a track outlives its last detection: the history length the predictor reads (10)
    track_steps: int = 10

    def __post_init__(self):
        check_range("obs_noise.position_std_m", self.position_std_m, 0.0, 5.0)
        check_range("obs_noise.heading_std_rad", self.heading_std_rad, 0.0, 3.2)
        check_range("obs_noise.detect_prob", self.detect_prob, 0.0, 1.0)
        check_range("obs_noise.track_steps", self.track_steps, 0, 1000)


@dataclasses.dataclass(frozen=True)
class MetricsConfig:
    """What an episode's social metrics count (docs/metrics.md). Distances between bodies are
    surface to surface: the robot's footprint (its disk, or its capsule with
    ``robot.body_length_m``) to a human's disk, 0 at contact."""

    # steps with a human closer than this, body to body: about the edge of intimate space (0.45 m)
    space_inner_m: float = 0.5
    # and closer than this: inside personal space (0.45-1.2 m)
    space_outer_m: float = 1.0
    # a step on which the robot does not move (a turn in place, a blocked step) with a human
    # this close counts as freezing
    freeze_m: float = 1.0
    # a time-out whose last ``stuck_steps`` steps brought no new closest approach to the goal (by
    # at least ``stuck_m``, geodesic) is "stuck": a fifth of the default time limit
    stuck_steps: int = 100
    stuck_m: float = 0.1
    # time-to-collision (steps) reads this when no human approaches within it
    ttc_cap_steps: float = 50.0

    def __post_init__(self):
        check_range("metrics.space_inner_m", self.space_inner_m, 0.0, 10.0)
        check_range("metrics.space_outer_m", self.space_outer_m, self.space_inner_m, 10.0)
        check_range("metrics.freeze_m", self.freeze_m, 0.0, 10.0)
        check_range("metrics.stuck_steps", self.stuck_steps, 1, 100000)
        check_range("metrics.stuck_m", self.stuck_m, 0.0, 10.0)
        check_range("metrics.ttc_cap_steps", self.ttc_cap_steps, 1.0, 100000.0)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    scene: SceneConfig = SceneConfig()
    robot: RobotConfig = RobotConfig()
    camera: CameraConfig = CameraConfig()
    humans: HumanConfig = HumanConfig()
    max_steps: int = 500
    success_m: float = 0.2
    psc_m: float = 1.0
    # the released benchmark measures success and PSC with geodesic distances (walls count);
    # False: straight-line distances
    geodesic_metrics: bool = False
    # the benchmark's A*: forward within this heading error (degrees; 0 = one turn step of the
    # robot), and forced forward after three alternating turns (released: 15 and True)
    astar_tolerance_deg: float = 0.0
    astar_forced_forward: bool = False
    # what the robot observes of the humans: "oracle" (every human on the floor, through walls:
    # the paper), "fov" (the humans in view, in range and unoccluded)
    # or "noisy" (a detector and tracker over the fov tier: obs_noise)
    observe: str = "oracle"
    obs_noise: NoisyObsConfig = NoisyObsConfig()
    # the thresholds of the social metrics (they change no episode, only what is counted)
    metrics: MetricsConfig = MetricsConfig()

    @classmethod
    def from_dict(cls, d: dict, removed: dict | None = None) -> "EnvConfig":
        """The EnvConfig a ``dataclasses.asdict`` of one gives back (a results file's
        configuration). Fields it lacks take their defaults; a field no longer in the config is
        dropped while it holds the value in ``removed`` ({name: value}), else refused."""
        groups = {"scene": SceneConfig, "robot": RobotConfig, "camera": CameraConfig, "humans": HumanConfig,
                  "obs_noise": NoisyObsConfig, "metrics": MetricsConfig}
        known = {f.name for f in dataclasses.fields(cls)}
        kw = {}
        for k, v in d.items():
            if k not in known:
                if (removed or {}).get(k, object()) == v:
                    continue
                raise ValueError(f"env config: unknown field {k!r}")
            if k in groups:
                sub = {f.name for f in dataclasses.fields(groups[k])}
                bad = sorted(set(v) - sub)
                if bad:
                    raise ValueError(f"env config: unknown field {k}.{bad[0]}")
                v = groups[k](**v)
            kw[k] = v
        return cls(**kw)

    def __post_init__(self):
        if self.observe not in OBSERVE:
            raise ValueError(f"observe must be one of {list(OBSERVE)}; got {self.observe!r}")
        check_range("astar_tolerance_deg", self.astar_tolerance_deg, 0.0, 90.0)
        check_range("max_steps", self.max_steps, 1, 100000)
        check_range("success_m", self.success_m, 0.01, 5.0)
        check_range("psc_m", self.psc_m, 0.0, 10.0)


def scenario_config(name: str, **scene_overrides) -> SceneConfig:
    """The SceneConfig of a named scenario family, with overrides. ``ethucy:PATH`` replays the
    pedestrians of one ETH/UCY-format track file (or a folder holding one) in an open area."""
    if name.startswith("ethucy:"):
        from envs.ethucy import load_replay

        path = name.split(":", 1)[1]
        rep = load_replay(path)
        kw = dict(SCENARIOS["ethucy"], size_m=round(rep.size_m, 3), replay_path=path)
        kw.update(scene_overrides)
        return SceneConfig(scenario="ethucy", **kw)
    if name not in SCENARIOS or name == "ethucy":
        raise ValueError(f"scene.scenario must be one of apartments, buildings, ethucy:DIR; got {name!r}")
    kw = dict(SCENARIOS[name])
    kw.update(scene_overrides)
    return SceneConfig(scenario=name, **kw)


# Benchmark presets: the kinematics of each come from its source (shared notes, "Kinematics
# of the published evaluations"); only the human density and the share of waypoints near the
# robot's path are calibrated (the human-blind A* collides in 40-60% of episodes).
# The released benchmark's rules (Falcon's code, shared notes): a collision is contact with the
# robot's 1.1 m body, success and PSC on geodesic distances, A* forward within 15 degrees and
# forced forward after three alternating turns, and about 7% of episodes starting with a person
# inside the robot's footprint, and humans pushed aside by humans (``humans.avoidance=repel``).
RELEASED_RULES = {"robot": {"body_length_m": 1.1},
                  "humans": {"start_in_footprint": 0.07, "avoidance": "repel"},
                  "env": {"geodesic_metrics": True, "astar_tolerance_deg": 15.0, "astar_forced_forward": True}}


def _with(rules, robot=None, humans=None):
    return {"robot": {**rules.get("robot", {}), **(robot or {})},
            "humans": {**rules.get("humans", {}), **(humans or {})}, "env": dict(rules.get("env", {}))}


PRESETS = {
    # SocialNav-Map's own evaluation: robot 0.208 m / 14.3 deg, humans 0.0833 m x U(0.8, 1.2),
    # on the released benchmark's rules; recalibrated to 40 m^2 per human under them (A* collided
    # in 53.1 / 56.8 / 62.1% of the calibration's episode sets at 35: docs/results.md)
    "socialnav_map": _with(RELEASED_RULES, humans={"area_per_human_m2": 40.0}),
    # Falcon's current baseline configs: the same, with 4.77 deg turns (ang_speed 10); recalibrated
    # to 40 m^2 per human as well (A* collided in 61.9% of one calibration set at 35: docs/results.md)
    "falcon": _with(RELEASED_RULES, robot={"turn_deg": 4.77}, humans={"area_per_human_m2": 40.0}),
    # the two above on snmap's own rules before the benchmark's were measured (humans blocked by
    # humans, two disks, straight-line distances, A* within one turn step, starts 2 m apart),
    # kept so that the results measured on them reproduce
    "socialnav_map_blocking": _with({}),
    "falcon_blocking": _with({}, robot={"turn_deg": 4.77}),
    # Falcon's 2024 configs (the regime the paper's text describes): robot 0.0833 m / 4.77 deg
    # (snmap's rules)
    "falcon2024": _with({}, robot={"forward_m": 0.0833, "turn_deg": 4.77}),
    # snmap 0.1's default, kept so that earlier results stay reproducible: robot 0.25 m / 15 deg,
    # humans 0.25 m x U(0.8, 1.2) looping over 3 waypoints with 0-12 steps standing, instant turns
    "fast_crowd": _with({}, robot={"forward_m": 0.25, "turn_deg": 15.0},
                        humans={"step_m": 0.25, "route": "loop", "stand_min_steps": 0, "stand_max_steps": 12,
                                "turn_deg": 0.0}),
}
DEFAULT_PRESET = "socialnav_map"


def preset(name: str = DEFAULT_PRESET, scenario: str = "apartments", **env_overrides) -> EnvConfig:
    """The EnvConfig of a named benchmark preset on a scenario (``PRESETS`` lists the names)."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}; got {name!r}")
    p = PRESETS[name]
    kw = dict(scene=scenario_config(scenario), robot=RobotConfig(**p["robot"]),
              humans=HumanConfig(**p["humans"]), **p["env"])
    kw.update(env_overrides)
    return EnvConfig(**kw)


def apply_overrides(cfg: EnvConfig, items) -> EnvConfig:
    """``FIELD=VALUE`` strings (``humans.avoidance=repel``, ``robot.body_length_m=1.1``,
    ``geodesic_metrics=true``, ...) applied to an EnvConfig; each value is parsed as its field's
    type and validated by the config. Errors name the field."""
    for it in items or []:
        name, text = split_assignment(it, "env override", "FIELD=VALUE")
        parts = name.split(".")
        if len(parts) > 2:
            raise ValueError(f"env field {name!r}: at most one dot (e.g. humans.avoidance)")
        sub = getattr(cfg, parts[0], None) if len(parts) == 2 else cfg
        fields = {f.name: f for f in dataclasses.fields(sub)} if dataclasses.is_dataclass(sub) else {}
        leaf = parts[-1]
        if leaf not in fields or dataclasses.is_dataclass(getattr(sub, leaf)) or (len(parts) == 1 and leaf == "scene"):
            allowed = sorted([f.name for f in dataclasses.fields(EnvConfig) if not dataclasses.is_dataclass(getattr(cfg, f.name))]
                             + [f"{g}.{f.name}" for g in ("robot", "humans", "camera", "obs_noise", "metrics")
                                for f in dataclasses.fields(getattr(cfg, g))])
            raise ValueError(f"unknown env field {name!r}; allowed: {allowed}")
        value = parse_value(f"env field {name}", text, type(getattr(sub, leaf)).__name__)
        if len(parts) == 2:
            cfg = dataclasses.replace(cfg, **{parts[0]: dataclasses.replace(sub, **{leaf: value})})
        else:
            cfg = dataclasses.replace(cfg, **{leaf: value})
    return cfg
