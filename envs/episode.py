"""Episode sampling inside JAX: start, goal, geodesic distance and the humans' routes.

Rejection sampling under jit: candidates are scored as masks and one valid cell is drawn
with a Gumbel-style argmax; ``ok`` flags an episode for which no valid draw existed.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from envs.geometry import clearance, norm2, random_cell
from sncore.eikonal import distance_field, reachable

__all__ = ["Episode", "coarse_factor", "sample_episode"]


@flax.struct.dataclass
class Episode:
    heights: jax.Array  # float32[H, W] m
    clear_m: jax.Array  # float32[H, W] distance to the nearest occupied cell centre, m (capped)
    goal_field: jax.Array  # float32[H, W] cells, geodesic distance to the goal on the map inflated by the robot
    start: jax.Array  # [3] x, y (m), heading (rad)
    goal: jax.Array  # [2] m
    geodesic_m: jax.Array  # scalar
    human_valid: jax.Array  # bool[N]
    human_speed: jax.Array  # [N] m per step
    human_wp: jax.Array  # [N, K, 2] waypoint positions, m
    human_fields: jax.Array  # [N, K, h, w] coarse route fields (coarse cells) toward each waypoint
    ok: jax.Array  # bool: every draw found a valid candidate
    replay_xy: jax.Array  # [T + 1, N, 2] replayed pedestrians' positions per step ([1, N, 2] unused otherwise)
    replay_on: jax.Array  # bool[T + 1, N] present at that step


def coarse_factor(cfg_env):
    """Cells of the scene per cell of the humans' route grid (route_res_m / resolution_m, at least 1)."""
    return max(1, int(round(cfg_env.humans.route_res_m / cfg_env.scene.resolution_m)))


def sample_episode(key, heights, cfg_env, res: float):
    """Draw one episode on the floor plan ``heights`` (float32[H, W], m)."""
    hc, rc = cfg_env.humans, cfg_env.robot
    H, W = heights.shape
    occ = heights > 0
    clear = clearance(occ, res)
    margin = 1.4143 * res  # disk-vs-grid test is conservative by this much
    walk_r = clear - margin >= rc.radius_m
    k_goal, k_start, k_head, k_h = jax.random.split(key, 4)

    # goal, then a start at the wanted geodesic distance; retry a few goals
    lo, hi = cfg_env.scene.geodesic_min_m / res, cfg_env.scene.geodesic_max_m / res

    def attempt(carry, k):
        found, g, s, field = carry
        k1, k2 = jax.random.split(k)
        gr, gc, okg = random_cell(k1, walk_r)
        src = jnp.zeros((H, W), bool).at[gr, gc].set(True)
        f = distance_field(walk_r, src, enabled=~found)  # once found, later attempts are not taken
        cand = walk_r & (f >= lo) & (f <= hi)
        sr, sc, oks = random_cell(k2, cand)
        take = ~found & okg & oks
        g = jnp.where(take, jnp.array([gr, gc]), g)
        s = jnp.where(take, jnp.array([sr, sc]), s)
        field = jnp.where(take, f, field)
        return (found | take, g, s, field), None

    init = (jnp.bool_(False), jnp.zeros(2, jnp.int32), jnp.zeros(2, jnp.int32),
            jnp.zeros((H, W), jnp.float32))
    (found, g, s, goal_field), _ = jax.lax.scan(attempt, init, jax.random.split(k_goal, 4))
    goal = jnp.array([g[1], g[0]], jnp.float32) * res
    heading = jax.random.uniform(k_head, (), minval=-jnp.pi, maxval=jnp.pi)
    start = jnp.array([s[1] * res, s[0] * res, heading], jnp.float32)
    geodesic_m = goal_field[s[0], s[1]] * res

    # humans: routes on a coarse grid, biased to cross the robot's shortest path
    f = coarse_factor(cfg_env)
    src_s = jnp.zeros((H, W), bool).at[s[0], s[1]].set(True)
    start_field = distance_field(walk_r, src_s)
    on_path = (goal_field + start_field) <= goal_field[s[0], s[1]] + 1.0 / res
    walk_h = (clear - margin >= hc.radius_m)
    cw = walk_h[::f, ::f]
    cpath = on_path[::f, ::f] & cw
    h, w = cw.shape
    cyy, cxx = jnp.mgrid[:h, :w]
    cpos = jnp.stack([cxx, cyy], -1).astype(jnp.float32) * (f * res)  # world xy of coarse cells
    robot_far = norm2(cpos - start[None, None, :2]) > 2.0
    # the humans' space: coarse cells connected to the robot's start
    s_c = jnp.zeros((h, w), bool).at[s[0] // f, s[1] // f].set(True)
    comp = reachable(distance_field(cw | s_c, s_c)) & cw
    N, K = hc.max_humans, hc.waypoints
    free_area = jnp.sum(walk_h) * res * res
    n_area = jnp.clip(jnp.floor(free_area / hc.area_per_human_m2), hc.min_humans, hc.max_humans)
    n_h = n_area if hc.fixed_count < 0 else hc.fixed_count
    valid = jnp.arange(N, dtype=jnp.int32) < jnp.asarray(n_h, jnp.int32)

    def pick(k, mask, path_mask):
        k1, k2 = jax.random.split(k)
        use_path = jax.random.bernoulli(k1, hc.on_path_prob) & jnp.any(path_mask)
        r, c, okc = random_cell(k2, jnp.where(use_path, path_mask, mask))
        return jnp.array([r, c]), okc

    def one_human(taken, k):
        ks = jax.random.split(k, K)
        away = jnp.all(norm2(cpos[:, :, None, :] - taken[None, None]) > 1.2, axis=-1)
        m0 = comp & robot_far & away
        c0, ok0 = pick(ks[0], m0, m0 & cpath)
        cells, oks, prev = [c0], [ok0], c0
        for j in range(1, K):
            far = norm2(cpos - cpos[prev[0], prev[1]]) > 2.0
            cj, okj = pick(ks[j], comp & far, comp & far & cpath)
            cells.append(cj)
            oks.append(okj)
            prev = cj
        cells = jnp.stack(cells)
        taken = taken.at[jnp.argmax(jnp.all(taken > 1e5, -1))].set(cpos[c0[0], c0[1]])
        return taken, (cells, jnp.all(jnp.stack(oks)))

    taken0 = jnp.full((N, 2), 1e6, jnp.float32)
    _, (cells, hok) = jax.lax.scan(one_human, taken0, jax.random.split(k_h, N))  # cells [N, K, 2]
    if hc.start_in_footprint > 0:
        # The released benchmark starts some episodes with a person inside the robot's footprint
        # (about 7%): human 0 then starts on a cell within 0.2 m of the robot's centre, deep
        # enough that the first step's test counts the contact whatever either does. Its own key,
        # so the other draws are those of the option switched off.
        k_o1, k_o2 = jax.random.split(jax.random.fold_in(k_h, 2))
        inside = comp & (norm2(cpos - start[None, None, :2]) <= 0.2)
        r0, c0, ok0 = random_cell(k_o2, inside)
        take = jax.random.bernoulli(k_o1, hc.start_in_footprint) & ok0 & valid[0]
        cells = cells.at[0, 0].set(jnp.where(take, jnp.array([r0, c0]), cells[0, 0]))
    srcs = (cyy[None, None] == cells[..., 0, None, None]) & (cxx[None, None] == cells[..., 1, None, None])
    # route fields of the humans the episode uses (an unused human's never moves it: not solved)
    fields = jax.vmap(lambda sm, on: jax.vmap(lambda x: distance_field(cw, x, enabled=on))(sm))(srcs, valid)  # [N, K, h, w]
    wp = cpos[cells[..., 0], cells[..., 1]]  # [N, K, 2]
    ks = jax.random.split(jax.random.fold_in(k_h, 1), 1)[0]
    speed = jax.random.uniform(ks, (N,), minval=hc.speed_lo, maxval=hc.speed_hi) * hc.step_m
    ok = found & jnp.all(hok | ~valid)
    return Episode(heights=heights, clear_m=clear, goal_field=goal_field, start=start, goal=goal,
                   geodesic_m=geodesic_m, human_valid=valid, human_speed=speed, human_wp=wp,
                   human_fields=fields, ok=ok, replay_xy=jnp.zeros((1, N, 2), jnp.float32),
                   replay_on=jnp.zeros((1, N), bool))
