"""SocialNav-Map against the NumPy + scikit-fmm + scikit-image reference, stage by stage, per step.

Both start every step from the same state (the JAX policy's maps, marks and counters are copied
into the reference), see the same observation, and their obstacle window, dynamic layer, field,
short-term goal, action and the state each leaves for the next step (maps, marks, counters) are
compared. Every action that differs must have a named cause:
  - "ring tie": the two short-term goals differ but their field values agree within the solvers'
    difference (the iterative solver against fast marching), so either is a lowest ring cell;
  - "boundary angle": the heading error to the short-term goal is within 0.5 degrees of the
    15-degree turn threshold, where float32 against float64 decides;
  - "obstacle cell": the obstacle windows differ in a cell (projection rounding, float32 against
    float64, at a cell boundary) and the fields with it.
The JAX policy drives the robot; the long run (more episodes and steps) is marked slow.
"""

import math

import jax
import numpy as np
import pytest

from envs.config import CameraConfig, EnvConfig, HumanConfig, SceneConfig
from envs.env import SocialNavEnv
from experiments.reference import UNREACHABLE, ReferencePolicy
from sncore import policy as snm
from sncore.config import PolicyConfig
from tests.programs import jitted

CAM = CameraConfig(width=24, height=18)
PCFG = PolicyConfig.for_camera(CAM, map_cells=256, window_cells=64, max_humans=3)
FIELD_TOL = 1e-3  # cells: the iterative solver converges to fast marching's first-order values (measured 4e-5)


def _env(max_steps):
    return SocialNavEnv(EnvConfig(scene=SceneConfig(size_m=6.4, geodesic_min_m=1.5, geodesic_max_m=6.0, furniture=3),
                                  camera=CAM, humans=HumanConfig(max_humans=3, min_humans=2, area_per_human_m2=8.0),
                                  max_steps=max_steps))


@pytest.fixture(scope="module")
def compiled():
    return jax.jit(snm.act), {}


def _sync(ref, st):
    """Copy the JAX policy's state into the reference (before both take the step)."""
    ref.static_map = np.asarray(st.static_map).copy()
    ref.expire = np.asarray(st.expire).astype(np.int64)
    ref.marks = np.asarray(st.marks).copy()
    ref.lost, ref.last, ref.stuck, ref.t = int(st.lost), int(st.last), int(st.stuck), int(st.t)


def run_compare(env, cfg, act, keys, sync=True):
    """Per-step records of both policies on the episodes of ``keys``; without ``sync`` each keeps
    its own state for the whole episode (differences may then accumulate)."""
    step, reset = jitted(env, "step"), jitted(env, "reset")
    c = cfg.shapes
    recs = []
    for key in keys:
        s = reset(key)
        st = snm.init(cfg, s.obs)
        ref = ReferencePolicy(c, fmm_order=1)
        ref.reset(jax.tree_util.tree_map(np.asarray, s.obs))
        for _ in range(env.cfg.max_steps):
            obs = jax.tree_util.tree_map(np.asarray, s.obs)
            if sync:
                _sync(ref, st)
            t0 = ref.t
            st, a, info = act(cfg, st, s.obs)
            ra, rinfo = ref.step(obs)
            r0, c0 = rinfo["window_origin"]
            W = c.window_cells
            rdyn = ref.expire[r0:r0 + W, c0:c0 + W] >= t0
            jf, rf = np.asarray(info["field"]), rinfo["field"]
            both = (jf < 0.5 * UNREACHABLE) & (rf < 0.5 * UNREACHABLE)
            pose = obs["pose"]
            dist_goal = float(np.linalg.norm(obs["goal"] - pose[:2]))
            recs.append({
                "action": int(a), "ref_action": int(ra),
                "window_same": tuple(np.asarray(info["window_origin"])) == (r0, c0),
                "obstacle_cells": int((np.asarray(info["obstacles"]) != rinfo["obstacles"]).sum()),
                "dynamic_cells": int((np.asarray(info["dynamic"]) != rdyn).sum()),
                "reach_cells": int(((jf < 0.5 * UNREACHABLE) != (rf < 0.5 * UNREACHABLE)).sum()),
                "field_diff": float(np.abs(jf - rf)[both].max()) if both.any() else 0.0,
                "stg": np.asarray(info["stg"]), "ref_stg": rinfo["stg"], "jf": jf, "rf": rf,
                "has_path": bool(info["has_path"]), "near": dist_goal <= 2 * c.ring_outer_cells * c.resolution_m,
                "pose": pose, "start": ref.start, "humans": int(obs["humans_valid"].sum()),
                "dynamic_any": bool(np.asarray(info["dynamic"]).any()),
                # the state each leaves for the next step
                "state_same": (np.array_equal(np.asarray(st.static_map), ref.static_map)
                               and np.array_equal(np.asarray(st.expire), ref.expire)
                               and np.array_equal(np.asarray(st.marks), ref.marks)
                               and (int(st.lost), int(st.stuck), int(st.t)) == (ref.lost, ref.stuck, ref.t)),
            })
            s = step(s, a)
            if bool(s.pipeline_state.done):
                break
    return recs


def _cause(r, c):
    """The named cause of an action disagreement, or None."""
    if r["obstacle_cells"] > 0:
        return "obstacle cell"
    js, rs = r["stg"], r["ref_stg"]
    if rs is not None and not np.allclose(js, rs):
        jv = r["jf"][int(js[1]), int(js[0])]
        rv = r["rf"][int(rs[1]), int(rs[0])]
        if abs(jv - rv) <= FIELD_TOL + 1e-3:
            return "ring tie"
    # heading error to the short-term goal near the 15-degree threshold
    pose, start = r["pose"], r["start"]
    heading = pose[2] - start[2]
    half = PCFG.map_cells // 2
    d = pose[:2] - start[:2]
    cs, sn = math.cos(start[2]), math.sin(start[2])
    agent = np.array([cs * d[0] + sn * d[1], -sn * d[0] + cs * d[1]]) / PCFG.resolution_m + half
    for tgt in (js, rs):
        if tgt is None:
            continue
        # stg is in window cells; the window origin is the same (checked) so compare in window frame
        W = PCFG.window_cells
        hi = PCFG.map_cells - W
        r0 = min(max(int(round(agent[1])) - W // 2, 0), hi)
        c0 = min(max(int(round(agent[0])) - W // 2, 0), hi)
        a_l = agent - [c0, r0]
        ang = math.atan2(tgt[1] - a_l[1], tgt[0] - a_l[0])
        err = (ang - heading + math.pi) % (2 * math.pi) - math.pi
        if abs(abs(err) - math.radians(15.0)) <= math.radians(0.5):
            return "boundary angle"
    return None


def _check(recs, min_steps, need_branches=True):
    n = len(recs)
    assert n >= min_steps
    assert all(r["window_same"] for r in recs)
    assert sum(not r["state_same"] for r in recs) <= 0.01 * n
    # stages: obstacle windows and dynamic layers equal on almost every step, fields within tolerance
    assert sum(r["obstacle_cells"] > 0 for r in recs) <= 0.02 * n
    assert sum(r["dynamic_cells"] > 0 for r in recs) <= 0.02 * n
    clean = [r for r in recs if r["obstacle_cells"] == 0]
    assert all(r["reach_cells"] == 0 for r in clean)
    assert max(r["field_diff"] for r in clean) <= FIELD_TOL
    agree = sum(r["action"] == r["ref_action"] for r in recs)
    causes = [_cause(r, PCFG) for r in recs if r["action"] != r["ref_action"]]
    assert agree >= 0.99 * n, (agree, n, causes)
    assert None not in causes, causes
    if need_branches:  # the rare branches ran: humans stamped, near the goal, no path
        assert sum(r["dynamic_any"] for r in recs) >= 0.2 * n
        assert sum(r["near"] for r in recs) >= 5
        assert sum(not r["has_path"] for r in recs) >= 1
    return agree, n, causes


def test_stages_match_the_reference_per_step(compiled):
    """16 episodes of up to 200 steps with humans, the state copied in each step."""
    act, _ = compiled
    recs = run_compare(_env(200), snm.make_config(PCFG), act, [jax.random.PRNGKey(300 + e) for e in range(16)])
    agree, n, causes = _check(recs, 1000)
    print(f"actions agree on {agree}/{n} steps; disagreements: {causes}")


@pytest.mark.slow
def test_whole_episodes_match_the_reference_without_copying_state(compiled):
    """32 more episodes, each policy keeping its own maps and counters throughout."""
    act, _ = compiled
    recs = run_compare(_env(200), snm.make_config(PCFG), act, [jax.random.PRNGKey(400 + e) for e in range(32)],
                       sync=False)
    agree, n, causes = _check(recs, 1500)
    print(f"actions agree on {agree}/{n} steps; disagreements: {causes}")
