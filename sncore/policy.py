"""SocialNav-Map as a pure policy: ``init(config, obs) -> state``, ``act(config, state, obs)``.

``config`` is a ``SNMConfig`` pytree: the static ``PolicyConfig`` (shapes, camera) is aux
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

from sncore import coords, dynamic, planner, prediction, projection
from sncore.eikonal import distance_field
from sncore.config import Hyper, PolicyConfig

__all__ = ["SNMConfig", "PolicyState", "init", "act", "make_config", "VARIANTS"]


@flax.struct.dataclass
class SNMConfig:
    static: PolicyConfig = flax.struct.field(pytree_node=False)
    hyper: Hyper


@flax.struct.dataclass
class PolicyState:
    start: jax.Array  # [3] world pose at the first observation (map anchor)
    static: jax.Array  # bool[M, M] obstacles from depth
    expire: jax.Array  # int16 (or int32, ``dynamic.layer_dtype``)[M, M] dynamic layer (last active step)
    marks: jax.Array  # bool[M, M] collision marks, kept for the episode
    hist_xy: jax.Array  # [N, n, 2] world m, oldest first
    hist_valid: jax.Array  # bool[N, n]
    t: jax.Array  # int32 steps taken
    stuck: jax.Array  # int32 consecutive blocked steps
    lost: jax.Array  # int32 consecutive steps without a path
    last: jax.Array  # int32 previous action


VARIANTS = {
    "socialnav_map": {},
    "socialnav_map/no_intermediate_goal": {"intermediate_goal": False},
    "socialnav_map/no_history": {"history_prediction": False},
    "socialnav_map/no_orientation": {"orientation_prediction": False},
    "socialnav_map/no_fusion": {"fusion": False},
    "socialnav_map/no_dynamic_obstacles": {"dynamic_obstacles": False},
    "socialnav_map/velocity": {"velocity_predictor": True},
}


def make_config(static: PolicyConfig, hyper: Hyper | None = None, variant: str = "socialnav_map") -> SNMConfig:
    if variant not in VARIANTS:
        raise ValueError(f"unknown variant {variant!r}; allowed: {sorted(VARIANTS)}")
    hyper = (Hyper() if hyper is None else hyper).replace(**VARIANTS[variant])
    hyper.validate(static)
    return SNMConfig(static=static, hyper=jax.tree_util.tree_map(jnp.asarray, hyper))


def init(config: SNMConfig, obs) -> PolicyState:
    c = config.static
    M, N, n = c.map_cells, obs["humans_xy"].shape[0], c.history
    return PolicyState(start=jnp.asarray(obs["pose"], jnp.float32),
                       static=jnp.zeros((M, M), bool), expire=dynamic.empty_layer(M, dynamic.layer_dtype(c.max_steps)),
                       marks=jnp.zeros((M, M), bool), hist_xy=jnp.zeros((N, n, 2), jnp.float32),
                       hist_valid=jnp.zeros((N, n), bool), t=jnp.int32(0), stuck=jnp.int32(0),
                       lost=jnp.int32(0), last=jnp.int32(planner.FORWARD))


def _predicted_disks(config, st, obs):
    """Centres (world m) [P, 2], radii (m) [P], mask [P] of every disk to stamp this step."""
    h, c = config.hyper, config.static
    xy, heading, valid = obs["humans_xy"], obs["humans_heading"], obs["humans_valid"]
    K = c.horizon
    p_hist, ok_hist = prediction.history_prediction(st.hist_xy, st.hist_valid, K)
    p_orient = prediction.orientation_prediction(xy, heading, h.d_step, K)
    use_h = h.history_prediction & ok_hist  # [N]
    use_o = h.orientation_prediction
    # fused: both on -> blend; one on -> that one alone
    blended = prediction.fuse(p_hist, ok_hist, p_orient, h.w_base, h.alpha)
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
    centres = jnp.concatenate([xy[:, None], first, p_orient], axis=1).reshape(-1, 2)
    on = jnp.concatenate([jnp.ones((N, 1), bool), jnp.broadcast_to(first_on[:, None], (N, K)),
                          jnp.broadcast_to(second_on[:, None], (N, K))], axis=1)
    radii = jnp.concatenate([jnp.full((N, 1), h.r_human), jnp.full((N, 2 * K), h.pred_width)], axis=1)
    mask = on & valid[:, None] & h.dynamic_obstacles
    return centres, radii.reshape(-1), mask.reshape(-1), (p_hist, p_orient, fused)


def _mark_collision(marks, agent_cell, heading_map, width, cfg):
    """Mark cells 0.20-0.25 m ahead of the robot, 2 * width + 1 cells wide."""
    res = cfg.resolution_m
    ahead = jnp.array([0.20, 0.225, 0.25]) / res
    lat = jnp.arange(-4, 5, dtype=jnp.float32)
    d = jnp.array([jnp.cos(heading_map), jnp.sin(heading_map)])
    n = jnp.array([-d[1], d[0]])
    pts = agent_cell[None, None] + ahead[:, None, None] * d + lat[None, :, None] * n
    use = jnp.broadcast_to(jnp.abs(lat)[None, :] <= width, (3, 9))
    rc = jnp.round(pts).astype(jnp.int32).reshape(-1, 2)
    M = cfg.map_cells
    ok = use.ravel() & jnp.all((rc >= 0) & (rc < M), axis=-1)
    return marks.at[jnp.clip(rc[:, 1], 0, M - 1), jnp.clip(rc[:, 0], 0, M - 1)].max(ok)


def act(config: SNMConfig, st: PolicyState, obs):
    """One policy step -> (state, action int32, info dict for rendering)."""
    c, h = config.static, config.hyper
    res, W = c.resolution_m, c.window_cells
    pose = obs["pose"]
    # 1. static map
    static = projection.update_static_map(st.static, obs["depth"], pose, st.start, c)
    # 2. coordinates
    agent = coords.world_to_map(pose[:2], st.start, c)  # (col, row) map cells
    heading_map = coords.heading_to_map(pose[2], st.start)
    goal = coords.world_to_map(obs["goal"], st.start, c)
    # collision marks for a blocked forward step (wider when stuck repeatedly)
    stuck = jnp.where(obs["blocked"], st.stuck + 1, 0)
    marks = jnp.where(obs["blocked"], _mark_collision(st.marks, agent, heading_map, jnp.minimum(stuck, 4), c),
                      st.marks)
    # 3. prediction and 4. dynamic obstacles
    hist_xy, hist_valid = prediction.push_history(st.hist_xy, st.hist_valid, obs["humans_xy"],
                                                  obs["humans_valid"])
    st = st.replace(hist_xy=hist_xy, hist_valid=hist_valid)
    centres, radii, mask, preds = _predicted_disks(config, st, obs)
    expire = dynamic.stamp_disks(st.expire, coords.world_to_map(centres, st.start, c), radii / res, mask,
                                 st.t, h.t_decay, c.max_disk_cells)
    # 5. local window and planner
    r0, c0 = coords.window_origin(agent, c)
    win = lambda a: jax.lax.dynamic_slice(a, (r0, c0), (W, W))  # noqa: E731
    dyn_w = win(dynamic.active(expire, st.t))
    obstacles = win(static) | dyn_w | win(marks)
    off = jnp.stack([c0, r0]).astype(jnp.float32)
    agent_l, goal_l = agent - off, goal - off
    goal_w = coords.intermediate_goal(agent_l, goal_l, W, h.intermediate_goal)
    free, source = planner.traversable(obstacles, agent_l, goal_w, h.dilation, h.goal_dilation,
                                       c.max_dilation_cells)
    field = distance_field(free, source)
    stg, has_path = planner.short_term_goal(field, agent_l, c.ring_inner_cells, c.ring_outer_cells)
    # Goal cut off from the agent inside the window (an intermediate goal behind a wall):
    # head for the reachable cells nearest it instead. These solves run only then.
    retry = ~has_path
    source2 = planner.snap_to_reachable(free, agent_l, goal_w, h.goal_dilation, retry)
    field2 = distance_field(free, source2, enabled=retry)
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
    flip = ((action == planner.LEFT) & (st.last == planner.RIGHT)) | ((action == planner.RIGHT) & (st.last == planner.LEFT))
    action = jnp.where(flip, st.last, action)
    ok = has_path | near
    lost = jnp.where(ok, 0, st.lost + 1)
    give_up = lost > c.give_up_steps
    action = jnp.where(ok, action, jnp.where(give_up, planner.STOP, planner.LEFT)).astype(jnp.int32)
    marks = jnp.where(ok, marks, False)
    new = st.replace(static=static, expire=expire, marks=marks, t=st.t + 1, stuck=stuck, lost=lost,
                     last=action)
    info = {"window_origin": jnp.stack([r0, c0]), "obstacles": obstacles, "dynamic": dyn_w,
            "field": field, "stg": stg, "goal_window": goal_w, "has_path": has_path,
            "path": planner.trace_path(field, agent_l), "pred_history": preds[0],
            "pred_orientation": preds[1], "pred_fused": preds[2]}
    return new, action, info
