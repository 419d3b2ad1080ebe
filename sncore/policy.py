"""SocialNav-Map as a pure policy: ``init(config, obs) -> state``, ``act(config, state, obs)``.

``config`` is a ``SNMConfig`` pytree: its ``shapes`` (a ``PolicyConfig``: map, window, camera) are aux
data, the ``Hyper`` scalars are leaves, so jit traces them and a sweep (or the ablation
switches) reuse one compiled function. Everything vmaps over episodes.

Observation (from ``envs``): depth [h, w] (m, 0 = no return), pose [3] (world x, y, heading),
goal [2], humans_xy [N, 2], humans_heading [N], humans_valid [N], blocked (last forward step
moved less than 0.15 m).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from sncore import coords, dynamic, planner, prediction, projection, safety
from sncore.eikonal import distance_field
from sncore.config import Hyper, PolicyConfig

__all__ = ["SNMConfig", "PolicyState", "init", "act", "make_config"]


@flax.struct.dataclass
class SNMConfig:
    shapes: PolicyConfig = flax.struct.field(pytree_node=False)
    hyper: Hyper


@flax.struct.dataclass
class PolicyState:
    start: jax.Array  # [3] world pose at the first observation (map anchor)
    static_map: jax.Array  # bool[M, M] the static map: obstacles from depth
    expire: jax.Array  # int16 (or int32, ``dynamic.layer_dtype``)[M, M] dynamic layer (last active step)
    marks: jax.Array  # bool[M, M] collision marks, kept for the episode
    hist_xy: jax.Array  # [N, n, 2] world m, oldest first
    hist_valid: jax.Array  # bool[N, n]
    t: jax.Array  # int32 steps taken
    stuck: jax.Array  # int32 consecutive blocked steps
    lost: jax.Array  # int32 consecutive steps without a path
    last: jax.Array  # int32 previous action
    win_origin: jax.Array = None  # int32[2] (row, col) of the planning window (read when ``recentre_every`` > 1)


def make_config(shapes: PolicyConfig, hyper: Hyper | None = None) -> SNMConfig:
    """The policy's configuration: ``shapes`` and ``hyper`` (default ``Hyper()``), range-checked
    (one line naming the field). A named variant's configuration: ``sncore.variants.config``."""
    hyper = Hyper() if hyper is None else hyper
    hyper.validate(shapes)
    return SNMConfig(shapes=shapes, hyper=jax.tree_util.tree_map(jnp.asarray, hyper))


def init(config: SNMConfig, obs) -> PolicyState:
    c = config.shapes
    M, N, n = c.map_cells, obs["humans_xy"].shape[0], c.history
    return PolicyState(start=jnp.asarray(obs["pose"], jnp.float32),
                       static_map=jnp.zeros((M, M), bool), expire=dynamic.empty_layer(M, dynamic.layer_dtype(c.max_steps)),
                       marks=jnp.zeros((M, M), bool), hist_xy=jnp.zeros((N, n, 2), jnp.float32),
                       hist_valid=jnp.zeros((N, n), bool), t=jnp.int32(0), stuck=jnp.int32(0),
                       lost=jnp.int32(0), last=jnp.int32(planner.FORWARD), win_origin=jnp.zeros(2, jnp.int32))


def predicted_disks(config, st, obs):
    """Every disk to stamp this step: centres (world m) [P, 2], radii (cells) [P], mask [P], the
    predictions (history, orientation, fused) for drawing, and each disk's life (steps) [P].
    The first N (1 + 2K) disks are, per human, its position and its two predicted trajectories.

    A human's current position gets an ``r_human`` disk that lives ``t_decay`` steps; each
    stamped predicted point a ``pred_width`` disk, or with ``band_footprint`` the released band
    of small disks across the heading, living ``pred_decay`` steps (``t_decay`` when it is -1).
    """
    h, c = config.hyper, config.shapes
    res = c.resolution_m
    xy, heading, valid = obs["humans_xy"], obs["humans_heading"], obs["humans_valid"]
    K = c.horizon
    p_hist, ok_hist = prediction.history_prediction(st.hist_xy, st.hist_valid, K)
    p_orient = prediction.orientation_prediction(xy, heading, h.d_step, K)
    use_h = h.history_prediction & ok_hist  # [N]
    use_o = h.orientation_prediction
    # fused: both on -> blend; one on -> that one alone
    blended = prediction.fuse(p_hist, ok_hist, p_orient, h.w_base, h.alpha, h.fusion_points)
    fused = jnp.where(use_h[:, None, None] & use_o, blended, jnp.where(use_h[:, None, None], p_hist, p_orient))
    any_pred = use_h | use_o  # [N]
    # without fusion both predictions are stamped, unblended
    first = jnp.where(h.fusion, fused, jnp.where(use_h[:, None, None], p_hist, p_orient))
    first_on = any_pred
    second_on = ~h.fusion & use_h & use_o
    # the velocity predictor replaces all of the above (orientation while the history is short)
    p_vel, ok_vel = prediction.velocity_prediction(st.hist_xy, st.hist_valid, h.v_lag_decay, h.v_scale,
                                                   h.v_damping, K)
    p_vel = jnp.where(ok_vel[:, None, None], p_vel, p_orient)
    vp = h.velocity_predictor
    first = jnp.where(vp, p_vel, first)
    fused = jnp.where(vp, p_vel, fused)
    first_on = jnp.where(vp, True, first_on)
    second_on = jnp.where(vp, False, second_on)
    N = xy.shape[0]
    on = valid[:, None] & h.dynamic_obstacles  # [N, 1]
    band = h.band_footprint
    pred_life = jnp.where(h.pred_decay < 0, h.t_decay, h.pred_decay)
    # per human: its position, then the first and the second predicted trajectory (K points each)
    centres = jnp.concatenate([xy[:, None], first, p_orient], axis=1)  # [N, 1 + 2K, 2]
    pred_on = jnp.concatenate([jnp.broadcast_to(first_on[:, None], (N, K)),
                               jnp.broadcast_to(second_on[:, None], (N, K))], axis=1) & on  # [N, 2K]
    mask = jnp.concatenate([on, pred_on & ~band], axis=1)  # predicted disks off under the band footprint
    radii = jnp.concatenate([jnp.full((N, 1), h.r_human / res), jnp.full((N, 2 * K), h.pred_width / res)], axis=1)
    life = jnp.concatenate([jnp.full((N, 1), h.t_decay), jnp.full((N, 2 * K), pred_life)], axis=1)
    # the released band around each predicted point (off without it)
    # (k counts 1..K along each of the two trajectories)
    b_xy, b_r = prediction.band_samples(centres[:, 1:].reshape(2 * N, K, 2), jnp.repeat(heading, 2), K)
    S = b_r.shape[-1]
    b_xy, b_r = b_xy.reshape(N, 2 * K, S, 2), b_r.reshape(N, 2 * K, S)  # cells
    b_on = jnp.broadcast_to(pred_on[..., None], b_r.shape) & band & (b_r > 0)
    return (jnp.concatenate([centres.reshape(-1, 2), b_xy.reshape(-1, 2)]),
            jnp.concatenate([radii.reshape(-1), b_r.reshape(-1)]),
            jnp.concatenate([mask.reshape(-1), b_on.reshape(-1)]),
            (p_hist, p_orient, fused),
            jnp.concatenate([life.reshape(-1), jnp.full((b_r.size,), pred_life)]))


def mark_collision(marks, agent_cell, heading_map, width, cfg, released=False):
    """Mark cells ahead of the robot, 2 * width + 1 cells wide: 0.20 / 0.225 / 0.25 m ahead, or
    with ``released`` (traced bool) the released program's 0.20 / 0.25 m."""
    res = cfg.resolution_m
    ahead = jnp.array([0.20, 0.225, 0.25]) / res
    lat = jnp.arange(-4, 5, dtype=jnp.float32)
    d = jnp.array([jnp.cos(heading_map), jnp.sin(heading_map)])
    n = jnp.array([-d[1], d[0]])
    pts = agent_cell[None, None] + ahead[:, None, None] * d + lat[None, :, None] * n
    row_on = jnp.where(released, jnp.array([True, False, True]), jnp.array([True, True, True]))
    use = row_on[:, None] & (jnp.abs(lat)[None, :] <= width)
    rc = jnp.round(pts).astype(jnp.int32).reshape(-1, 2)
    M = cfg.map_cells
    ok = use.ravel() & jnp.all((rc >= 0) & (rc < M), axis=-1)
    return marks.at[jnp.clip(rc[:, 1], 0, M - 1), jnp.clip(rc[:, 0], 0, M - 1)].max(ok)


def mark_width(stuck, released):
    """Half-width (cells) of the collision marks after ``stuck`` >= 1 consecutive blocked steps:
    min(stuck, 4) (3-9 cells wide), or the released program's min(stuck - 1, 2) (1, 3, 5)."""
    return jnp.where(released, jnp.clip(stuck - 1, 0, 2), jnp.minimum(stuck, 4))


def _window(st, agent, c):
    """Top-left (row, col) of the planning window: centred on the robot at step 0 and every
    ``recentre_every`` steps (every step by default); kept in between unless the robot came
    within the short-term-goal ring (+2 cells) of its edge."""
    r, col = coords.window_origin(agent, c)
    if c.recentre_every == 1:
        return r, col
    margin = c.ring_outer_cells + 2
    rel = agent - jnp.stack([st.win_origin[1], st.win_origin[0]]).astype(jnp.float32)
    near_edge = jnp.any((rel < margin) | (rel > c.window_cells - 1 - margin))
    due = (st.t % c.recentre_every == 0) | near_edge
    return jnp.where(due, r, st.win_origin[0]), jnp.where(due, col, st.win_origin[1])


def act(config: SNMConfig, st: PolicyState, obs):
    """One policy step -> (state, action int32, info dict for rendering)."""
    c, h = config.shapes, config.hyper
    res, W = c.resolution_m, c.window_cells
    pose = obs["pose"]
    # 1. static map
    static_map = projection.update_static_map(st.static_map, obs["depth"], pose, st.start, c, h.released_clearing)
    # 2. coordinates
    agent = coords.world_to_map(pose[:2], st.start, c)  # (col, row) map cells
    heading_map = coords.heading_to_map(pose[2], st.start)
    goal = coords.world_to_map(obs["goal"], st.start, c)
    # collision marks for a blocked forward step (wider when stuck repeatedly)
    stuck = jnp.where(obs["blocked"], st.stuck + 1, 0)
    marks = jnp.where(obs["blocked"], mark_collision(st.marks, agent, heading_map, mark_width(stuck, h.released_marks),
                                                      c, h.released_marks), st.marks)
    # 3. prediction and 4. dynamic obstacles
    hist_xy, hist_valid = prediction.push_history(st.hist_xy, st.hist_valid, obs["humans_xy"],
                                                  obs["humans_valid"])
    st = st.replace(hist_xy=hist_xy, hist_valid=hist_valid)
    centres, radii, mask, preds, life = predicted_disks(config, st, obs)
    expire = dynamic.stamp_disks(st.expire, coords.world_to_map(centres, st.start, c), radii, mask,
                                 st.t, life, c.max_disk_cells)
    # 5. local window (re-centred on the robot every ``recentre_every`` steps) and planner
    r0, c0 = _window(st, agent, c)
    win = lambda a: jax.lax.dynamic_slice(a, (r0, c0), (W, W))  # noqa: E731
    dyn_w = win(dynamic.active(expire, st.t))
    obstacles = win(static_map) | dyn_w | win(marks)
    off = jnp.stack([c0, r0]).astype(jnp.float32)
    agent_l, goal_l = agent - off, goal - off
    goal_w = coords.intermediate_goal(agent_l, goal_l, W, h.intermediate_goal)
    free, source = planner.traversable(obstacles, agent_l, goal_w, h.dilation, h.goal_dilation,
                                       c.max_dilation_cells)
    # the released planner's cost next to obstacles, added to the fields the short-term goal
    # reads (computed only where it is on)
    around = h.around_cost * jax.lax.cond(h.around_cost > 0, planner.around_cost,
                                          lambda f: jnp.zeros(f.shape, jnp.float32), free)
    field = distance_field(free, source) + around
    stg, has_path = planner.short_term_goal(field, agent_l, c.ring_inner_cells, c.ring_outer_cells)
    # Goal cut off from the agent inside the window (an intermediate goal behind a wall):
    # head for the reachable cells nearest it instead. These solves run only then.
    retry = ~has_path
    source2 = planner.snap_to_reachable(free, agent_l, goal_w, h.goal_dilation, retry)
    field2 = distance_field(free, source2, enabled=retry) + around
    stg2, has_path2 = planner.short_term_goal(field2, agent_l, c.ring_inner_cells, c.ring_outer_cells)
    field = jnp.where(retry, field2, field)
    stg = jnp.where(retry, stg2, stg)
    has_path = has_path | has_path2
    dist_goal = jnp.linalg.norm(obs["goal"] - pose[:2])
    near = dist_goal <= 2 * c.ring_outer_cells * res  # close: aim at the goal itself
    target = jnp.where(near, goal_l, stg)
    action = planner.choose_action(agent_l, heading_map, target, dist_goal <= c.stop_m, jnp.bool_(True))
    # No path: the released code stops, which ends the episode. Collision marks are the usual
    # culprit (they can close a door), so drop them and turn to look around; stop only after
    # a full turn's worth of steps without a path.
    # No dithering: a turn right after the opposite turn keeps the previous direction (the
    # short-term goal can flip between two near-equal cells as the view changes).
    flip = (((action == planner.LEFT) & (st.last == planner.RIGHT)) | ((action == planner.RIGHT) & (st.last == planner.LEFT))) \
        & h.turn_lock
    action = jnp.where(flip, st.last, action)
    ok = has_path | near
    lost = jnp.where(ok, 0, st.lost + 1)
    give_up = lost > c.give_up_steps
    action = jnp.where(ok, action, jnp.where(give_up, planner.STOP, planner.LEFT)).astype(jnp.int32)
    marks = jnp.where(ok, marks, False)
    # SocialNav-Map+'s safety layer: out of the way of where the humans walk next. The no-dithering
    # rule above reads the planner's own last action: a turn the layer forced must not make the
    # planner's turn back count as a flip (that kept the robot turning a full circle).
    planned = action
    vel = safety.constant_velocity(st.hist_xy, st.hist_valid, h.safe_window)
    clear = safety.clearances(pose, c.robot_forward_m, obs["humans_xy"], vel,
                              safety.walking(obs["humans_valid"], vel, h.safe_min_speed), h.safety_steps, c.horizon)
    ahead = agent_l + (c.robot_forward_m / res) * jnp.stack([jnp.cos(heading_map), jnp.sin(heading_map)])
    forward_ok = safety.static_clear(win(static_map) | win(marks), ahead, h.dilation, c.max_dilation_cells)
    stay = jnp.where(h.safe_turn_toward, planner.turn_side(agent_l, heading_map, target), planner.LEFT)
    action, evaded = safety.safe_action(action, clear, forward_ok, h.safe_m, h.safety, stay)
    new = st.replace(static_map=static_map, expire=expire, marks=marks, t=st.t + 1, stuck=stuck, lost=lost,
                     last=planned, win_origin=jnp.stack([r0, c0]))
    info = {"window_origin": jnp.stack([r0, c0]), "obstacles": obstacles, "dynamic": dyn_w,
            "field": field, "stg": stg, "goal_window": goal_w, "has_path": has_path,
            "path": planner.trace_path(field, agent_l), "pred_history": preds[0],
            "pred_orientation": preds[1], "pred_fused": preds[2], "evaded": evaded}
    return new, action, info
