"""The social-navigation environment as a brax ``Env``, and a batched lockstep rollout.

All state lives in ``State.pipeline_state`` (a ``SimState``), so brax's wrappers work.
Actions: 0 stop, 1 forward, 2 turn left, 3 turn right. An episode ends on stop, on a human
collision (a human's centre closer than robot + human radius to the robot's centre, or with
``robot.body_length_m`` to its capsule's axis) or after ``max_steps`` steps.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
from math import ceil as math_ceil

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

with contextlib.redirect_stdout(io.StringIO()):  # brax -> mujoco.mjx prints "Failed to import warp"
    from brax.envs.base import Env, State

from envs.config import EnvConfig
from envs.episode import Episode, coarse_factor, sample_episode
from envs.floorplan import generate
from envs.geometry import cell_of, disk_clear, dot2, mul_exact_terms, norm2, wrap_angle
from envs.humans import HumanState, init_humans, replay_humans, step_humans
from envs.raycast import render_depth
from sncore.actions import FORWARD, LEFT, RIGHT, STOP
from sncore.eikonal import UNREACHABLE, distance_field

__all__ = ["SimState", "SocialNavEnv", "Tally", "STOP", "FORWARD", "LEFT", "RIGHT"]



@flax.struct.dataclass
class Tally:
    """The social metrics' running counts of an episode (docs/metrics.md; thresholds in
    ``EnvConfig.metrics``): read when it ends, never by the robot or the humans."""

    start_overlap: jax.Array  # bool: a human inside the robot's footprint at the start
    best_goal_m: jax.Array  # float32 closest geodesic approach to the goal so far (m)
    progress_t: jax.Array  # int32 the step of the last such approach closer by at least stuck_m
    min_ttc: jax.Array  # float32 smallest time-to-collision (steps, capped)
    inner_steps: jax.Array  # int32 steps with a human within space_inner_m, body to body
    outer_steps: jax.Array  # int32 ... within space_outer_m
    min_wall_m: jax.Array  # float32 smallest clearance (m) of the robot's centre to an occupied cell's centre
    turning_rad: jax.Array  # float32 total heading change (rad)
    turns: jax.Array  # int32 turns in place
    freeze_steps: jax.Array  # int32 steps without moving while a human is within freeze_m
    collider: jax.Array  # int32 who closed the gap at the collision (envs.metrics.COLLIDERS), 0 without one


@flax.struct.dataclass
class SimState:
    ep: Episode
    humans: HumanState
    pose: jax.Array  # [3] x, y (m), heading (rad)
    t: jax.Array  # int32 steps taken
    done: jax.Array  # bool
    stopped: jax.Array  # bool: the robot called stop
    collided: jax.Array  # bool: human collision
    blocked: jax.Array  # bool: the last forward step was blocked
    path_m: jax.Array  # path length walked
    psc_steps: jax.Array  # steps with every human >= psc_m away
    min_human_m: jax.Array  # closest approach to any human
    bumps: jax.Array  # int32 blocked forward steps
    key: jax.Array
    # the ``noisy`` observation tier's tracks (None for the others): last detected position [N, 2]
    # (m) and heading [N] (rad), steps since that detection int32[N]
    track_xy: jax.Array = None
    track_heading: jax.Array = None
    track_age: jax.Array = None
    # with humans that react to the robot: the same episode's humans without the robot, and the
    # sums the disturbance metrics read (None otherwise: zero by construction)
    ghost: HumanState = None
    dev_sum: jax.Array = None  # sum over steps of the mean distance (m) of a human from its robot-free self
    extra_path: jax.Array = None  # sum over humans of path walked (m) minus the robot-free path
    tally: Tally = None  # the social metrics' counts


class SocialNavEnv(Env):
    """Point-goal navigation among walking humans on procedural (or fixed) floor plans.

    Args:
      cfg: EnvConfig.
      heights: optional float32[H, W] fixed floor plan (m); default: a new procedural plan
        of ``cfg.scene.scenario`` per episode, or for ``ethucy`` the open area of the replayed
        tracks (each episode then starts at a random time of the recording).
    """

    def __init__(self, cfg: EnvConfig = EnvConfig(), heights=None):
        self.cfg = cfg
        self.res = cfg.scene.resolution_m
        self.replay = None
        if cfg.scene.scenario == "ethucy":
            from envs import ethucy

            if heights is not None:
                raise ValueError("heights (a fixed map) cannot be combined with scene.scenario ethucy (the area comes from the tracks)")
            rep = ethucy.load_replay(cfg.scene.replay_path)
            heights = ethucy.open_area(cfg.scene.size_m, self.res, cfg.scene.wall_height_m)
            self.replay = (jnp.asarray(rep.xy), jnp.asarray(rep.present))
            # frames (0.4 s) per simulator step
            self.frames_per_step = ethucy.sim_step_s(cfg.humans.step_m) / ethucy.FRAME_S
        self.fixed_heights = None if heights is None else jnp.asarray(heights, jnp.float32)
        self.route_factor = coarse_factor(cfg)
        # humans that react to the robot: track the robot-free episode for the disturbance metrics
        self.disturbs = self.replay is None and (cfg.humans.react_to_robot or cfg.humans.avoidance in ("social_force", "orca"))
        self.depth_obs = True  # observe() renders the camera (False: obs has no "depth")
        self._blind = None

    def _identity(self):
        """What this environment's programs depend on: its config, whether it renders depth, and
        the arrays it holds (the fixed plan, the replayed tracks) by content. Environments built
        alike compare equal, so a second one (each ``snmap`` command builds its own) is served the
        first one's traced and compiled programs (the rollout's program cache, jax's trace cache)
        instead of tracing and lowering them again (15-30 s a pool program)."""
        arrays = self.__dict__.get("_arrays")
        if arrays is None:
            def digest(a):
                a = np.asarray(a)
                return a.shape, str(a.dtype), hashlib.sha256(a.tobytes()).hexdigest()

            held = [self.fixed_heights, *(self.replay or ())]
            arrays = tuple(None if a is None else digest(a) for a in held)
            self._arrays = arrays
        return self.cfg, arrays, self.depth_obs

    def __eq__(self, other):
        return type(other) is type(self) and self._identity() == other._identity()

    def __hash__(self):
        return hash(self._identity())

    def without_depth(self) -> "SocialNavEnv":
        """This environment with no depth image in its observations: the same episodes, humans
        and robot motion (rendering draws nothing from the state's key), without the camera's
        cost, for policies that never read ``obs["depth"]`` (oracle baselines). Cached, so that
        rollouts of several such policies share one environment object (and compiled programs)."""
        if not self.depth_obs:
            return self
        if self._blind is None:
            blind = copy.copy(self)
            blind.depth_obs = False
            blind._blind = blind
            self._blind = blind
        return self._blind

    def _replay_episode(self, key, ep: Episode) -> Episode:
        """Pick a start time of the recording and the ``max_humans`` pedestrians present longest
        in the episode's span; their positions interpolated to every simulator step. Of 8 random
        start times the first keeps every pedestrian 1 m clear of the robot's start for the first
        10 steps (none walks into it at once); failing that, the one with the largest clearance."""
        xy, present = self.replay
        F, P = present.shape
        N, T = ep.human_valid.shape[0], self.cfg.max_steps
        span = int(math_ceil(T * self.frames_per_step)) + 2

        def candidate(k):
            t0 = jax.random.randint(k, (), 0, max(F - span, 1))
            win = jax.lax.dynamic_slice(present, (t0, 0), (min(span, F), P))
            count, idx = jax.lax.top_k(win.sum(0).astype(jnp.int32), min(N, P))
            if N > P:
                count = jnp.concatenate([count, jnp.zeros(N - P, count.dtype)])
                idx = jnp.concatenate([idx, jnp.zeros(N - P, idx.dtype)])
            u = t0 + jnp.arange(T + 1, dtype=jnp.float32) * self.frames_per_step
            f0 = jnp.clip(jnp.floor(u).astype(jnp.int32), 0, F - 1)
            f1 = jnp.minimum(f0 + 1, F - 1)
            w = (u - f0)[:, None, None]
            a, b = xy[f0][:, idx], xy[f1][:, idx]  # [T + 1, N, 2]
            valid = count > 0
            on = present[f0][:, idx] & present[f1][:, idx] & valid[None]
            pos = (1 - w) * a + w * b
            d = norm2(pos[:10] - ep.start[None, None, :2])
            return valid, pos, on, jnp.min(jnp.where(on[:10], d, jnp.inf))

        valid, pos, on, clear = jax.vmap(candidate)(jax.random.split(key, 8))
        ok = clear >= 1.0
        j = jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(clear))
        return ep.replace(human_valid=valid[j], replay_xy=pos[j], replay_on=on[j])

    # brax Env interface ---------------------------------------------------------------
    @property
    def observation_size(self):
        c = self.cfg.camera
        return {"depth": (c.height, c.width), "pose": (3,), "goal": (2,)}

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"

    def reset(self, rng) -> State:
        k_plan, k_ep, k_h, k_s = jax.random.split(rng, 4)
        heights = generate(k_plan, self.cfg.scene) if self.fixed_heights is None else self.fixed_heights
        ep = sample_episode(k_ep, heights, self.cfg, self.res)
        if self.replay is not None:
            ep = self._replay_episode(jax.random.fold_in(k_ep, 11), ep)
            hs = replay_humans(ep, 0)
        else:
            hs = init_humans(k_h, ep, self.cfg)
        d0 = self.human_distance(ep.start[:2], hs, ep)
        rc = self.cfg.robot
        r, c = cell_of(ep.start[:2], self.res, ep.clear_m.shape)
        tally = Tally(start_overlap=self.body_gap(ep.start, hs, ep) < rc.radius_m + self.cfg.humans.radius_m,
                      best_goal_m=self._goal_m(ep, ep.start[:2]), progress_t=jnp.int32(0),
                      min_ttc=jnp.float32(self.cfg.metrics.ttc_cap_steps), inner_steps=jnp.int32(0),
                      outer_steps=jnp.int32(0), min_wall_m=ep.clear_m[r, c], turning_rad=jnp.float32(0.0),
                      turns=jnp.int32(0), freeze_steps=jnp.int32(0), collider=jnp.int32(0))
        sim = SimState(ep=ep, humans=hs, pose=ep.start, t=jnp.int32(0), done=jnp.bool_(False),
                       stopped=jnp.bool_(False), collided=jnp.bool_(False), blocked=jnp.bool_(False),
                       path_m=jnp.float32(0.0), psc_steps=jnp.int32(0), min_human_m=d0,
                       bumps=jnp.int32(0), key=k_s, tally=tally)
        if self.disturbs:
            sim = sim.replace(ghost=hs, dev_sum=jnp.float32(0.0), extra_path=jnp.float32(0.0))
        if self.cfg.observe == "noisy":
            N = hs.xy.shape[0]
            sim = self.track(sim.replace(track_xy=jnp.zeros((N, 2), jnp.float32), track_heading=jnp.zeros(N, jnp.float32),
                                         track_age=jnp.full(N, 1 << 20, jnp.int32)))
        return State(pipeline_state=sim, obs=self.observe(sim), reward=jnp.float32(0.0),
                     done=jnp.float32(0.0), metrics={}, info={})

    def step(self, state: State, action) -> State:
        sim = state.pipeline_state
        new = self.sim_step(sim, jnp.asarray(action, jnp.int32).reshape(()))
        # finished episodes stay as they are (masking, as brax's EvalWrapper expects)
        new = jax.tree_util.tree_map(lambda a, b: jnp.where(sim.done, a, b), sim, new)
        reward = (jnp.where(new.done & ~sim.done & self.success(new), 1.0, 0.0) - 0.01).astype(jnp.float32)
        return state.replace(pipeline_state=new, obs=self.observe(new), reward=reward,
                             done=new.done.astype(jnp.float32))

    # simulation ---------------------------------------------------------------------------
    def human_distance(self, xy, hs, ep):
        """Centre distance (m) from xy [2] to the nearest present human; inf when none is present."""
        d = norm2(hs.xy - xy[None, :])
        return jnp.min(jnp.where(ep.human_valid & hs.present, d, jnp.inf))

    def body_gap(self, pose, hs, ep):
        """Closest centre-to-footprint distance (m) from the robot at ``pose`` to any human: the
        disk's centre, or with ``robot.body_length_m`` the nearest point of the capsule's axis."""
        rc = self.cfg.robot
        rel = hs.xy - pose[None, :2]
        if rc.body_length_m > 0:
            half = 0.5 * rc.body_length_m - rc.radius_m  # the axis' half length
            u = jnp.array([jnp.cos(pose[2]), jnp.sin(pose[2])])
            t = jnp.clip(dot2(rel, u[None]), -half, half)
            rel = rel - t[:, None] * u[None]
        d = norm2(rel)
        return jnp.min(jnp.where(ep.human_valid & hs.present, d, jnp.inf))

    def near_distances(self, ep, xy, targets, reach_m: float):
        """Distances (m) from xy [2] to targets [M, 2] as the benchmark measures them: straight-line
        (``geodesic_metrics`` off), or geodesic around walls: the straight line where it crosses
        no occupied cell (32 samples), else a distance field seeded at the robot on a patch of
        +-``reach_m`` around it (inf beyond the patch, or where no way leads within it)."""
        d = norm2(targets - xy[None])
        if not self.cfg.geodesic_metrics:
            return d
        H, W = ep.heights.shape
        occ = ep.heights > 0
        frac = jnp.linspace(0.0, 1.0, 32)[None, :, None]
        pts = xy[None, None] + frac * (targets - xy[None])[:, None]
        r = jnp.clip(jnp.round(pts[..., 1] / self.res).astype(jnp.int32), 0, H - 1)
        c = jnp.clip(jnp.round(pts[..., 0] / self.res).astype(jnp.int32), 0, W - 1)
        sight = ~jnp.any(occ[r, c], axis=-1)
        half = int(math_ceil(reach_m / self.res)) + 2
        P = 2 * half + 1
        pr = jnp.round(xy[1] / self.res).astype(jnp.int32)
        pc = jnp.round(xy[0] / self.res).astype(jnp.int32)
        padded = jnp.pad(occ, half, constant_values=True)
        free = ~jax.lax.dynamic_slice(padded, (pr, pc), (P, P))  # patch centred on the robot's cell
        src = jnp.zeros((P, P), bool).at[half, half].set(True)
        tr = jnp.round(targets[:, 1] / self.res).astype(jnp.int32) - pr + half
        tc = jnp.round(targets[:, 0] / self.res).astype(jnp.int32) - pc + half
        inside = (tr >= 0) & (tr < P) & (tc >= 0) & (tc < P)
        # solved only when a target out of sight lies on the patch (the others read d or inf)
        field = distance_field(free | src, src, enabled=jnp.any(inside & ~sight))
        g = field[jnp.clip(tr, 0, P - 1), jnp.clip(tc, 0, P - 1)]  # cells
        g = jnp.where(inside & (g < 0.5 * UNREACHABLE), jnp.maximum(g * self.res, d), jnp.inf)
        return jnp.where(sight, d, g)

    def sim_step(self, sim: SimState, action) -> SimState:
        cfg, rc = self.cfg, self.cfg.robot
        k_h, k_next = jax.random.split(sim.key)
        th = sim.pose[2]
        turn = jnp.deg2rad(rc.turn_deg)
        th_new = wrap_angle(th + jnp.where(action == LEFT, turn, 0.0) - jnp.where(action == RIGHT, turn, 0.0))
        fwd = action == FORWARD
        d = jnp.array([jnp.cos(th), jnp.sin(th)])
        # Like Habitat's navmesh, a step that would hit something slides along it: try the
        # full step, else its x or its y component alone. The disk must be clear at the end
        # and along the way (no tunnelling through thin walls).
        frac = jnp.array([[0.25], [0.5], [0.75], [1.0]])
        steps = rc.forward_m * jnp.stack([d, d * jnp.array([1.0, 0.0]), d * jnp.array([0.0, 1.0])])
        ok = jax.vmap(lambda v: jnp.all(disk_clear(sim.ep.clear_m, self.res, sim.pose[:2][None, :] + mul_exact_terms(frac, v[None, :]),
                                                   rc.radius_m)))(steps)
        pick = jnp.argmax(ok)
        delta = jnp.where(fwd & jnp.any(ok), steps[pick], 0.0)
        moved = norm2(delta)
        xy = sim.pose[:2] + delta
        blocked = fwd & (moved < 0.6 * rc.forward_m)  # the released code's test (0.15 of 0.25 m)
        pose = jnp.array([xy[0], xy[1], th_new])
        if self.replay is not None:
            hs = replay_humans(sim.ep, sim.t + 1, sim.humans)
        else:
            hs = step_humans(k_h, sim.humans, sim.ep, xy, cfg, self.res, self.route_factor, robot_prev_xy=sim.pose[:2],
                             robot_heading=th_new)
        ghost, dev_sum, extra_path = sim.ghost, sim.dev_sum, sim.extra_path
        if self.disturbs:  # the same key: the robot-free episode's humans, exactly
            ghost = step_humans(k_h, sim.ghost, sim.ep, xy, cfg, self.res, self.route_factor,
                                robot_prev_xy=sim.pose[:2], robot_seen=False)
            on = sim.ep.human_valid & hs.present
            n_on = jnp.sum(on.astype(jnp.float32))
            dev = jnp.where(on, norm2(hs.xy - ghost.xy), 0.0)
            dev_sum = dev_sum + jnp.where(n_on > 0, jnp.sum(dev) / jnp.maximum(n_on, 1.0), 0.0)
            walked = norm2(hs.xy - sim.humans.xy) - norm2(ghost.xy - sim.ghost.xy)
            extra_path = extra_path + jnp.sum(jnp.where(on, walked, 0.0))
        dmin = self.human_distance(xy, hs, sim.ep)
        collided = self.body_gap(pose, hs, sim.ep) < rc.radius_m + cfg.humans.radius_m
        d_psc = dmin
        if cfg.geodesic_metrics:  # humans behind a wall are as far as the way around it
            d_h = self.near_distances(sim.ep, xy, hs.xy, cfg.psc_m + 0.5)
            d_psc = jnp.min(jnp.where(sim.ep.human_valid & hs.present, d_h, jnp.inf))
        stopped = action == STOP
        t = sim.t + 1
        done = stopped | collided | (t >= cfg.max_steps)
        new = SimState(ep=sim.ep, humans=hs, pose=pose, t=t, done=done, stopped=stopped,
                        collided=collided, blocked=blocked,
                        path_m=sim.path_m + moved,
                        psc_steps=sim.psc_steps + (d_psc >= cfg.psc_m).astype(jnp.int32),
                        min_human_m=jnp.minimum(sim.min_human_m, dmin),
                        bumps=sim.bumps + blocked.astype(jnp.int32), key=k_next,
                        track_xy=sim.track_xy, track_heading=sim.track_heading, track_age=sim.track_age,
                        ghost=ghost, dev_sum=dev_sum, extra_path=extra_path,
                        tally=self._tally(sim, action, pose, hs, moved, collided, t))
        return self.track(new) if cfg.observe == "noisy" else new

    def _goal_m(self, ep, xy):
        """The geodesic distance (m) from xy [2] to the goal, read from the goal's field at xy's cell
        (on the map inflated by the robot; inf where the cell is cut off from the goal)."""
        r, c = cell_of(xy, self.res, ep.goal_field.shape)
        g = ep.goal_field[r, c]
        return jnp.where(g < 0.5 * UNREACHABLE, g * self.res, jnp.inf)

    def _tally(self, sim, action, pose, hs, moved, collided, t) -> Tally:
        """The social metrics' counts after one step from ``sim`` to (``pose``, ``hs``)."""
        cfg, rc, mc = self.cfg, self.cfg.robot, self.cfg.metrics
        ty, ep = sim.tally, sim.ep
        reach = rc.radius_m + cfg.humans.radius_m
        on = ep.human_valid & hs.present
        gap = self.body_gap(pose, hs, ep) - reach  # body to body (m); inf without humans
        goal_m = self._goal_m(ep, pose[:2])
        better = goal_m <= ty.best_goal_m - mc.stuck_m
        # time-to-collision: each present human's centre, the robot's and this step's displacements
        # extrapolated; the smallest time (steps) at which the centres come within the disks' reach
        p = hs.xy - pose[None, :2]
        v = (hs.xy - sim.humans.xy) - (pose[:2] - sim.pose[:2])[None]
        a, b, c0 = dot2(v, v), 2.0 * dot2(p, v), dot2(p, p) - reach * reach
        disc = b * b - 4.0 * a * c0
        root = (-b - jnp.sqrt(jnp.maximum(disc, 0.0))) / jnp.maximum(2.0 * a, 1e-12)
        ttc = jnp.where(c0 <= 0.0, 0.0, jnp.where((a > 0) & (b < 0) & (disc >= 0), root, jnp.inf))
        ttc = jnp.minimum(jnp.min(jnp.where(on, ttc, jnp.inf)), mc.ttc_cap_steps)
        # who closed the gap: the robot's move against the humans where they were, the humans' against
        # the robot where it was (both, or neither alone: "both"; a start inside the footprint: "start")
        robot_alone = self.body_gap(pose, sim.humans, ep) < reach
        human_alone = self.body_gap(sim.pose, hs, ep) < reach
        who = jnp.where(ty.start_overlap, 4, jnp.where(robot_alone & ~human_alone, 1,
                                                        jnp.where(human_alone & ~robot_alone, 2, 3)))
        r, c = cell_of(pose[:2], self.res, ep.clear_m.shape)
        turned = (action == LEFT) | (action == RIGHT)
        return Tally(start_overlap=ty.start_overlap, best_goal_m=jnp.where(better, goal_m, ty.best_goal_m),
                     progress_t=jnp.where(better, t, ty.progress_t), min_ttc=jnp.minimum(ty.min_ttc, ttc),
                     inner_steps=ty.inner_steps + (gap < mc.space_inner_m).astype(jnp.int32),
                     outer_steps=ty.outer_steps + (gap < mc.space_outer_m).astype(jnp.int32),
                     min_wall_m=jnp.minimum(ty.min_wall_m, ep.clear_m[r, c]),
                     turning_rad=ty.turning_rad + jnp.abs(wrap_angle(pose[2] - sim.pose[2])),
                     turns=ty.turns + turned.astype(jnp.int32),
                     freeze_steps=ty.freeze_steps + ((moved == 0.0) & (gap < mc.freeze_m)).astype(jnp.int32),
                     collider=jnp.where(collided, who, 0).astype(jnp.int32))

    def success(self, sim: SimState):
        dist = self.near_distances(sim.ep, sim.pose[:2], sim.ep.goal[None], self.cfg.success_m + 0.5)[0]
        return sim.stopped & ~sim.collided & (dist <= self.cfg.success_m)

    def visible(self, sim: SimState):
        """bool[N]: humans in the horizontal field of view, within range, and not hidden behind
        anything taller than the camera along the line of sight (32 samples per sight line)."""
        cfg = self.cfg
        hs, ep = sim.humans, sim.ep
        rel = hs.xy - sim.pose[None, :2]
        ang = wrap_angle(jnp.arctan2(rel[:, 1], rel[:, 0]) - sim.pose[2])
        dist = norm2(rel)
        in_fov = (jnp.abs(ang) <= jnp.deg2rad(cfg.camera.hfov_deg) / 2) & (dist <= cfg.camera.max_depth_m)
        # stop short of the body: the human's own radius is not an occluder
        frac = jnp.linspace(0.0, 1.0, 32)[None, :, None] * jnp.maximum(dist - cfg.humans.radius_m, 0.0)[:, None, None]
        pts = sim.pose[None, None, :2] + frac * (rel / jnp.maximum(dist, 1e-6)[:, None])[:, None, :]
        H, W = ep.heights.shape
        c = jnp.clip(jnp.round(pts[..., 0] / self.res).astype(jnp.int32), 0, W - 1)
        r = jnp.clip(jnp.round(pts[..., 1] / self.res).astype(jnp.int32), 0, H - 1)
        clear = jnp.all(ep.heights[r, c] <= cfg.camera.height_m, axis=-1)
        return in_fov & clear & hs.present

    def track(self, sim: SimState) -> SimState:
        """The ``noisy`` tier's detector and tracker after a step: each human in view is detected
        with probability ``detect_prob``, at its position plus N(0, position_std_m^2) per axis and
        its heading plus N(0, heading_std_rad^2); a track keeps its last detection and counts the
        steps since. The draws come from ``fold_in(key, 13)``: the other tiers' episodes are
        unchanged."""
        nc = self.cfg.obs_noise
        hs = sim.humans
        N = hs.xy.shape[0]
        k_d, k_p, k_h = jax.random.split(jax.random.fold_in(sim.key, 13), 3)
        seen = self.visible(sim) & sim.ep.human_valid & (jax.random.uniform(k_d, (N,)) < nc.detect_prob)
        xy = hs.xy + nc.position_std_m * jax.random.normal(k_p, (N, 2))
        heading = wrap_angle(hs.heading + nc.heading_std_rad * jax.random.normal(k_h, (N,)))
        return sim.replace(track_xy=jnp.where(seen[:, None], xy, sim.track_xy),
                           track_heading=jnp.where(seen, heading, sim.track_heading),
                           track_age=jnp.where(seen, 0, jnp.minimum(sim.track_age, 1 << 20) + 1))

    def observe(self, sim: SimState):
        cfg = self.cfg
        ep, hs = sim.ep, sim.humans
        valid = ep.human_valid & hs.present
        xy, heading = hs.xy, hs.heading
        if cfg.observe == "noisy":
            valid = ep.human_valid & (sim.track_age <= cfg.obs_noise.track_steps)
            xy, heading = sim.track_xy, sim.track_heading
        elif cfg.observe == "fov":
            valid = valid & self.visible(sim)
        obs = {"pose": sim.pose, "goal": ep.goal,
               "humans_xy": xy, "humans_heading": heading, "humans_valid": valid,
               "blocked": sim.blocked, "t": sim.t}
        if self.depth_obs:
            obs["depth"] = render_depth(cfg.camera, ep.heights, self.res, sim.pose, hs.xy, ep.human_valid & hs.present,
                                        cfg.humans.radius_m, cfg.humans.height_m,
                                        key=jax.random.fold_in(sim.key, 7))
        return obs
