"""The released program's stages (``socialnav_map/released`` and its departures, one by one)
against hand-built cases and closed forms: the band's offsets and weights, the fusion of the
first three points, one-step predictions, the around cost, the clearing rule, the marks'
growth and re-centring the window every 10 steps."""

import dataclasses
import math

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from sncore import coords, dynamic, planner, prediction, projection
from sncore import policy as snm
from sncore import variants
from sncore.config import Hyper, PolicyConfig

CAM_W, CAM_H = 24, 18
PCFG = PolicyConfig(cam_width=CAM_W, cam_height=CAM_H, map_cells=256, window_cells=64, max_humans=3)
ACT = jax.jit(snm.act)


def _obs(pose, goal=(9.0, 5.0), humans=None, heading=None):
    xy = np.zeros((3, 2), np.float32)
    hd = np.zeros(3, np.float32)
    valid = np.zeros(3, bool)
    if humans is not None:
        xy[0], hd[0], valid[0] = humans, heading, True
    return {"pose": jnp.asarray(pose, jnp.float32), "goal": jnp.asarray(goal, jnp.float32),
            "depth": jnp.zeros((CAM_H, CAM_W)), "humans_xy": jnp.asarray(xy), "humans_heading": jnp.asarray(hd),
            "humans_valid": jnp.asarray(valid), "blocked": jnp.bool_(False)}


def test_band_offsets_weights_and_disks_follow_the_released_rule():
    K = 10
    pred = jnp.asarray(np.stack([np.arange(1, K + 1) * 0.1, np.zeros(K)], -1)[None], jnp.float32)  # [1, K, 2]
    heading = jnp.array([0.0])  # facing +x: "left" is +y
    centres, radii = (np.asarray(a) for a in prediction.band_samples(pred, heading, K))
    offs = [-0.15, -0.10, -0.05, 0.0, 0.05, 0.10]
    np.testing.assert_allclose(centres[0, :, :, 1], np.broadcast_to(offs, (K, 6)), atol=1e-6)
    np.testing.assert_allclose(centres[0, :, :, 0], np.broadcast_to(np.asarray(pred)[0, :, :1], (K, 6)), atol=1e-6)
    # hand-computed weights (1 - 0.5 k / 10)(1 - 0.3 |o| / 0.125)
    assert radii[0, 0, 0] == 3.0  # k=1, o=-0.15: 0.95 * 0.64 = 0.608
    assert radii[0, 3, 0] == 3.0  # k=4, o=-0.15: 0.80 * 0.64 = 0.512
    assert radii[0, 4, 0] == 1.0  # k=5: 0.75 * 0.64 = 0.48
    assert radii[0, 9, 3] == 1.0  # k=10, o=0: exactly 0.5, not > 0.5
    assert radii[0, 8, 3] == 3.0  # k=9, o=0: 0.55
    want = np.empty((K, 6))
    for k in range(1, K + 1):
        for j, o in enumerate(offs):
            w = (1 - 0.5 * k / K) * (1 - 0.3 * abs(o) / 0.125)
            want[k - 1, j] = 3.0 if w > 0.5 else (1.0 if w > 0.2 else -1.0)
    np.testing.assert_array_equal(radii[0], want)
    # a heading of +90 degrees turns the band onto the x axis, left = -x
    centres2, _ = prediction.band_samples(pred, jnp.array([math.pi / 2]), K)
    np.testing.assert_allclose(np.asarray(centres2)[0, 0, :, 0] - 0.1, -np.asarray(offs), atol=1e-6)


def test_released_fusion_blends_only_the_first_three_points():
    p_hist = jnp.ones((2, 10, 2))
    p_orient = jnp.zeros((2, 10, 2))
    fused = np.asarray(prediction.fuse(p_hist, jnp.array([True, False]), p_orient, 0.1, 0.3, 3.0))
    k = np.arange(1, 11)
    want = np.where(k <= 3, 0.1 * 0.3 ** k, 0.0)
    np.testing.assert_allclose(fused[0, :, 0], want, rtol=1e-6)
    assert not fused[1].any()  # no history: orientation alone
    # without a point limit every point is blended (snmap's default, w_base 1, alpha 0.5)
    full = np.asarray(prediction.fuse(p_hist, jnp.array([True, True]), p_orient, 1.0, 0.5))
    np.testing.assert_allclose(full[0, :, 0], 0.5 ** k, rtol=1e-6)


def _walk(hyper, steps=6, gone_at=None):
    """A human walking +x at 0.1 m/step from (6, 6), facing +x; absent from step ``gone_at``."""
    cfg = snm.make_config(PCFG, hyper)
    st = snm.init(cfg, _obs([5.0, 5.0, 0.0]))
    for t in range(steps):
        here = gone_at is None or t < gone_at
        st, _, info = ACT(cfg, st, _obs([5.0, 5.0, 0.0], humans=[6.0 + 0.1 * t, 6.0] if here else None,
                                        heading=0.0))
    return st, cfg


def _active_at(st, cfg, xy):
    cell = np.round(np.asarray(coords.world_to_map(jnp.asarray(xy, jnp.float32), st.start, cfg.shapes))).astype(int)
    return bool(np.asarray(dynamic.active(st.expire, st.t - 1))[cell[1], cell[0]])


@pytest.mark.parametrize("pred_decay,alive_after", [(0.0, False), (5.0, True), (-1.0, True)])
def test_predicted_disks_live_pred_decay_steps_and_the_trail_t_decay(pred_decay, alive_after):
    h = Hyper(d_step=0.1, pred_decay=pred_decay, orientation_prediction=True, history_prediction=False)
    last = 6.0 + 0.1 * 4  # the human's last position (step 4); it is gone at step 5
    far = [last + 1.0, 6.0]  # its k = 10 orientation prediction from there
    st, cfg = _walk(h, steps=5)
    assert _active_at(st, cfg, far) and _active_at(st, cfg, [last, 6.0])  # the step it was stamped
    st, cfg = _walk(h, steps=6, gone_at=5)
    assert _active_at(st, cfg, far) == alive_after  # one step later
    assert _active_at(st, cfg, [last, 6.0])  # the current position's disk lives t_decay = 5 steps


def test_around_cost_against_a_hand_case_and_a_brute_force():
    free = np.ones((15, 15), bool)
    free[7, 7] = False
    cost = np.asarray(planner.around_cost(jnp.asarray(free)))
    dmax = math.hypot(4, 4)
    assert cost[7, 8] == pytest.approx(dmax - 1.0)
    assert cost[8, 8] == pytest.approx(dmax - math.sqrt(2))
    assert cost[3, 3] == pytest.approx(0.0, abs=1e-6)  # the band's corner: d = dmax
    assert cost[7, 11] == pytest.approx(dmax - 4.0)
    assert cost[7, 12] == 0.0 and cost[7, 7] == 0.0  # outside the band; the blocked cell itself
    rng = np.random.default_rng(3)
    free = rng.random((40, 50)) > 0.08
    got = np.asarray(planner.around_cost(jnp.asarray(free)))
    blocked = np.argwhere(~free)
    d = np.full(free.shape, np.inf)
    for r in range(40):
        for c in range(50):
            if not free[r, c]:
                continue
            near = blocked[(np.abs(blocked[:, 0] - r) <= 4) & (np.abs(blocked[:, 1] - c) <= 4)]
            if len(near):
                d[r, c] = np.hypot(near[:, 0] - r, near[:, 1] - c).min()
    band = np.isfinite(d)
    want = np.where(band, d[band].max() - np.where(band, d, 0), 0.0)
    np.testing.assert_allclose(got, want, atol=1e-5)
    # the NumPy reference policy's own implementation agrees
    from experiments.reference import ReferencePolicy

    np.testing.assert_allclose(ReferencePolicy.around(free), want, atol=1e-9)


def test_around_cost_moves_the_short_term_goal_off_a_wall():
    """On a field that descends along a wall, the released cost picks a ring cell further from it."""
    cfg_on = snm.make_config(PCFG, Hyper(around_cost=1.0))
    cfg_off = snm.make_config(PCFG, Hyper(around_cost=0.0))
    pose = [5.0, 5.0, 0.0]
    obs = _obs(pose, goal=(8.0, 5.1))  # ahead along the wall
    st = snm.init(cfg_on, obs)
    half = PCFG.map_cells // 2
    static = np.zeros((PCFG.map_cells,) * 2, bool)
    static[half + 6, half - 30:half + 60] = True  # a wall 0.3 m to the left: inflated, 3 cells away
    st = st.replace(static_map=jnp.asarray(static))
    _, _, i_on = ACT(cfg_on, st, obs)
    _, _, i_off = ACT(cfg_off, st, obs)
    assert float(i_off["stg"][1]) == 32.0  # straight ahead, the agent's row
    assert float(i_on["stg"][1]) <= 30.0  # two rows or more further from the wall (row + 6)


def test_released_clearing_keeps_cells_next_to_a_fresh_hit():
    old = np.zeros((8, 8), bool)
    old[2, 2] = old[5, 6] = old[0, 7] = True  # three remembered obstacles
    obst = np.zeros((8, 8), bool)
    obst[2, 3] = True  # a fresh hit beside (2, 2)
    floor = np.zeros((8, 8), bool)
    floor[2, 2] = floor[5, 6] = floor[4, 4] = True  # seen as floor this frame
    ours = np.asarray(projection.merge_frame(jnp.asarray(old), jnp.asarray(obst), jnp.asarray(floor), False))
    rel = np.asarray(projection.merge_frame(jnp.asarray(old), jnp.asarray(obst), jnp.asarray(floor), True))
    assert not ours[2, 2] and rel[2, 2]  # floor-only clears it; the released rule keeps it (hit next door)
    assert not ours[5, 6] and not rel[5, 6]  # far from any hit: both clear it
    assert ours[0, 7] and rel[0, 7]  # not seen: kept
    assert ours[2, 3] and rel[2, 3]
    assert ours.sum() == 2 and rel.sum() == 3


@pytest.mark.parametrize("released,widths", [(True, [1, 3, 5, 5]), (False, [3, 5, 7, 9])])
def test_collision_marks_grow_with_consecutive_blocked_steps(released, widths):
    """Facing +x on a 5 cm grid both rules mark the columns 4 and 5 cells ahead (0.225 m rounds to 4)."""
    agent = jnp.array([100.0, 120.0])
    for stuck, w in zip([1, 2, 3, 4], widths):
        width = snm.mark_width(jnp.int32(stuck), jnp.bool_(released))
        m = np.asarray(snm.mark_collision(jnp.zeros((256, 256), bool), agent, 0.0, width, PCFG, jnp.bool_(released)))
        rr, cc = np.nonzero(m)
        assert len(rr) == 2 * w, (stuck, len(rr))
        assert set(cc - 100) == {4, 5}
        assert rr.max() - rr.min() == w - 1 and (rr.min() + rr.max()) // 2 == 120


def test_window_is_recentred_every_10_steps():
    cfg = snm.make_config(dataclasses.replace(PCFG, recentre_every=10))
    cfg1 = snm.make_config(PCFG)
    origins, origins1 = [], []
    st = snm.init(cfg, _obs([5.0, 5.0, 0.0]))
    st1 = snm.init(cfg1, _obs([5.0, 5.0, 0.0]))
    for t in range(12):  # the robot slides 0.1 m (2 cells) per step along +x
        o = _obs([5.0 + 0.1 * t, 5.0, 0.0], goal=(9.5, 5.0))
        st, _, info = ACT(cfg, st, o)
        st1, _, info1 = ACT(cfg1, st1, o)
        origins.append(tuple(np.asarray(info["window_origin"])))
        origins1.append(tuple(np.asarray(info1["window_origin"])))
    assert len(set(origins[:10])) == 1 and origins[10] != origins[9] and origins[11] == origins[10]
    assert origins[10] == origins1[10]  # re-centred: as the every-step window
    # every 2 steps: kept on odd steps, moved on even ones (the robot moves 2 cells a step)
    cfg2 = snm.make_config(dataclasses.replace(PCFG, recentre_every=2))
    st2, origins2 = snm.init(cfg2, _obs([5.0, 5.0, 0.0])), []
    for t in range(5):
        st2, _, info2 = ACT(cfg2, st2, _obs([5.0 + 0.1 * t, 5.0, 0.0], goal=(9.5, 5.0)))
        origins2.append(tuple(np.asarray(info2["window_origin"])))
    assert [origins2[t] == origins2[t - 1] for t in range(1, 5)] == [True, False, True, False]
    assert len(set(origins1)) == 12  # every step, the window follows the robot
    # near the window's edge it re-centres before the 10th step
    st = snm.init(cfg, _obs([5.0, 5.0, 0.0]))
    seen = []
    for t in range(8):  # 0.6 m (12 cells) per step: 32 - 12 t reaches the ring's margin at t = 3
        st, _, info = ACT(cfg, st, _obs([5.0 + 0.6 * t, 5.0, 0.0], goal=(12.0, 5.0)))
        seen.append(tuple(np.asarray(info["window_origin"])))
    assert seen[1] == seen[0] and seen[3] != seen[0]


def test_released_method_values_and_overrides():
    h = variants.variant_hyper("socialnav_map/released")
    assert (float(h.w_base), float(h.alpha), float(h.fusion_points), float(h.pred_decay)) == (0.1, 0.3, 3.0, 0.0)
    assert bool(h.band_footprint) and bool(h.released_clearing) and bool(h.released_marks) and float(h.around_cost) == 1.0
    assert variants.variant_shapes("socialnav_map/released") == {"window_cells": 480, "recentre_every": 10}
    v = variants.variant_hyper("socialnav_map/released/no_history")
    assert not bool(v.history_prediction) and float(v.w_base) == 0.1
    # a user's setting is exact: it wins over the method's own value, also when it equals the default
    assert float(variants.variant_hyper("socialnav_map/released", {"alpha": 0.7}).alpha) == 0.7
    assert float(variants.variant_hyper("socialnav_map/released", {"alpha": 0.5}).alpha) == 0.5 == Hyper().alpha
    assert float(variants.variant_hyper("socialnav_map/released", {}).alpha) == 0.3
    # each departure alone changes one row of the pinned pre-departures method
    pre = variants.variant_hyper("socialnav_map/pre_departures")
    for name, (hv, sv) in variants.DEPARTURES.items():
        d = variants.variant_hyper(f"socialnav_map/released_{name}")
        diff = {k for k in Hyper.__dataclass_fields__ if getattr(d, k) != getattr(pre, k)}
        assert diff == set(hv), name
        shapes = variants.variant_shapes(f"socialnav_map/released_{name}")
        assert {k for k, v in shapes.items() if variants.variant_shapes("socialnav_map/pre_departures")[k] != v} == set(sv)


def test_bad_values_of_the_new_options_are_refused_by_name():
    with pytest.raises(ValueError, match=r"fusion_points must be in \[0.0, 100.0\]"):
        snm.make_config(PCFG, Hyper(fusion_points=101.0))
    with pytest.raises(ValueError, match="pred_decay must be in"):
        snm.make_config(PCFG, Hyper(pred_decay=-0.5))
    with pytest.raises(ValueError, match="around_cost must be in"):
        snm.make_config(PCFG, Hyper(around_cost=float("nan")))
    with pytest.raises(ValueError, match="recentre_every must be in"):
        PolicyConfig(recentre_every=0)


def test_the_policy_stamps_the_band_instead_of_the_disk():
    """One step, a human at (6, 6) facing +x, orientation only (0.1 m per predicted step):
    the band reaches 0.30 m to the right of the first points and 0.05 m around the last one;
    the 0.25 m disk the other way round."""
    base = dict(d_step=0.1, history_prediction=False)
    got = {}
    for band in (False, True):
        cfg = snm.make_config(PCFG, Hyper(band_footprint=band, **base))
        st = snm.init(cfg, _obs([5.0, 5.0, 0.0]))
        st, _, _ = ACT(cfg, st, _obs([5.0, 5.0, 0.0], humans=[6.0, 6.0], heading=0.0))
        got[band] = [_active_at(st, cfg, p) for p in ([6.1, 5.70], [7.05, 5.80], [7.0, 6.0], [6.5, 6.1])]
    assert got[True] == [True, False, True, True]
    assert got[False] == [False, True, True, True]


def test_departures_tables_recompute_from_the_runs(tmp_path):
    """The departures tables quote the paired numbers of the runs they read (methods: results.json;
    benchmark: the two runs' episodes.csv, paired by episode)."""
    from experiments import departures, stats

    rng = np.random.default_rng(1)
    seed_of = np.zeros(50, int)
    a, b = rng.random(50), rng.random(50)
    d = stats.paired(a, b, seed_of)
    doc = {"episodes": 50, "seeds": [0], "methods": {
        departures.REF: {k: {"mean": 0.5} for k in ("SR", "H_Coll", "Final")},
        "socialnav_map/released_fusion": {"paired_vs": {departures.REF: {k: d for k in ("SR", "H_Coll", "Final")}}}}}
    table = departures.method_table(doc)
    line = [ln for ln in table.splitlines() if ln.startswith("| fusion |")][0]
    want = f"{100 * d['mean']:+.2f} [{100 * d['ci95'][0]:+.2f}, {100 * d['ci95'][1]:+.2f}]"
    assert line.count(want) == 3 and "window" not in table
    assert "as a whole" not in table
    # the released method as a whole, from its own run's results.json (3 seeds of 50 here)
    whole = {"episodes": 50, "seeds": [0, 1, 2], "methods": {"socialnav_map/released": {
        "paired_vs": {"socialnav_map": {k: d for k in ("SR", "H_Coll", "Final")}}}}}
    last = [ln for ln in departures.method_table(doc, whole).splitlines() if "as a whole" in ln][0]
    assert last.count(want) == 3 and "on 150 episodes" in last
    for row, vals in [("default", np.concatenate([b, rng.random(20)])), ("body", a)]:  # paired on the common 50
        f = tmp_path / "benchmark" / row
        f.mkdir(parents=True)
        lines = ["method,seed,episode,SR,H_Coll,Final"]
        for m in departures.BENCH_METHODS:
            lines += [f"{m},0,{i},0,{v:.6g},{v:.6g}" for i, v in enumerate(vals)]
        (f / "episodes.csv").write_text("\n".join(lines) + "\n")
    bt = departures.bench_table(tmp_path)
    rows = [ln for ln in bt.splitlines() if ln.startswith("| body |")]
    assert len(rows) == 2
    a6, b6 = (np.array([float(f"{v:.6g}") for v in x]) for x in (a, b))
    d6 = stats.paired(a6, b6, seed_of)
    assert f"{100 * d6['mean']:+.2f} [{100 * d6['ci95'][0]:+.2f}, {100 * d6['ci95'][1]:+.2f}]" in rows[0]
    assert f"{100 * b6.mean():.2f} -> {100 * a6.mean():.2f}" in rows[0]


def test_departures_table_only_reads_the_finished_points(tmp_path, capsys):
    """`snmap departures --table-only` pairs the methods whose points are all there and runs none."""
    import json

    from experiments import departures, stats
    from experiments.cli import build_parser
    from experiments.flags import build_env
    from experiments.methods import resolve
    from experiments.points import code_stamp, fingerprint, point_path
    from envs.metrics import SOCIAL
    from experiments.stats import EXTRA

    args = build_parser().parse_args(["departures", "--part", "method", "--table-only", "--episodes", "5",
                                      "--out", str(tmp_path)])
    env = build_env(args)
    fp = fingerprint(env, 5)
    rng = np.random.default_rng(2)
    vals = {}
    (tmp_path / "points").mkdir()
    for m in (departures.REF, "socialnav_map/released_marks", "socialnav_map/released_fusion"):
        vals[m] = {k: rng.random(5) for k in stats.METRICS + EXTRA + SOCIAL}
        # the fusion point under another method's digest: never read as fusion's
        dg = resolve(m if m != "socialnav_map/released_fusion" else "socialnav_map/released_marks").digest(env)
        np.savez(point_path(tmp_path / "points", m, 0, fp + dg), c_code=json.dumps(code_stamp(resolve(m).code())),
                 **{f"m_{k}": v for k, v in vals[m].items()}, r_ok=np.ones(5, bool), r_redraws=np.zeros(5, int))
    assert departures.run(args) == 0
    table = (tmp_path / "departures.md").read_text()
    d = stats.paired(vals["socialnav_map/released_marks"]["Final"], vals[departures.REF]["Final"], np.zeros(5))
    line = [ln for ln in table.splitlines() if ln.startswith("| marks |")][0]
    assert line.split(" | ")[6] == f"{100 * d['mean']:+.2f} [{100 * d['ci95'][0]:+.2f}, {100 * d['ci95'][1]:+.2f}]"
    assert "| fusion |" not in table  # not finished (its file is another method's): no row


def test_a_departures_run_of_some_rows_keeps_every_finished_row_in_the_results(tmp_path, capsys):
    """`snmap departures --rows marks` on a folder where fusion had finished: results.json and
    episodes.csv still hold fusion (they are rewritten from every finished point, not only --rows)."""
    import json

    from experiments import departures, stats
    from experiments.cli import build_parser
    from experiments.flags import build_env
    from experiments.methods import resolve
    from experiments.points import code_stamp, fingerprint, point_path
    from envs.metrics import SOCIAL
    from experiments.stats import EXTRA

    args = build_parser().parse_args(["departures", "--part", "method", "--rows", "marks", "--episodes", "5",
                                      "--out", str(tmp_path)])
    env = build_env(args)
    fp = fingerprint(env, 5)
    rng = np.random.default_rng(3)
    (tmp_path / "points").mkdir()
    for m in (departures.REF, "socialnav_map/released_marks", "socialnav_map/released_fusion", "socialnav_map"):
        np.savez(point_path(tmp_path / "points", m, 0, fp + resolve(m).digest(env)),
                 c_code=json.dumps(code_stamp(resolve(m).code())),
                 **{f"m_{k}": rng.random(5) for k in stats.METRICS + EXTRA + SOCIAL}, r_ok=np.ones(5, bool),
                 r_redraws=np.zeros(5, int))
    assert departures.run(args) == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    assert {departures.REF, "socialnav_map/released_marks", "socialnav_map/released_fusion",
            "socialnav_map"} <= set(doc["methods"])
    assert "socialnav_map/released_fusion" in (tmp_path / "episodes.csv").read_text()


def test_without_fusion_the_band_covers_both_trajectories_alike():
    """released/no_fusion stamps the band along the history and the orientation trajectories,
    k counting 1..K along each (so the second one's far points are stamped too)."""
    h = Hyper(band_footprint=True, fusion=False, d_step=0.1)
    cfg = snm.make_config(PCFG, h)
    st = snm.init(cfg, _obs([5.0, 5.0, 0.0]))
    for t in range(4):  # walking +x at 0.1 m/step, facing +y: history says +x, heading says +y
        st, _, _ = ACT(cfg, st, _obs([5.0, 5.0, 0.0], humans=[6.0 + 0.1 * t, 6.0], heading=math.pi / 2))
    last = 6.3
    assert _active_at(st, cfg, [last + 1.0, 6.0])  # history's k = 10
    assert _active_at(st, cfg, [last, 7.0])  # orientation's k = 10


def test_the_committed_departure_points_are_found_by_the_command_that_made_them():
    """docs/results/departures' points are named by the fingerprint of the preset they ran on
    (``socialnav_map_blocking`` now) and each method's digest: a simulator field added since, or a
    default changed without a re-run, would orphan them (the command would silently run them
    again) and this fails."""
    import pathlib

    from envs.config import preset
    from envs.env import SocialNavEnv
    from experiments import departures
    from experiments.methods import resolve
    from experiments.points import fingerprint, point_path

    folder = pathlib.Path(__file__).resolve().parents[1] / "docs/results/departures/points"
    env = SocialNavEnv(preset("socialnav_map_blocking"))
    fp = fingerprint(env, 1000)
    for m in [departures.REF, "socialnav_map", *(f"socialnav_map/released_{r}" for r in
                                                 ("window", "fusion", "footprint", "decay", "around", "clearing", "marks"))]:
        assert point_path(folder, m, 0, fp + resolve(m).digest(env)).exists(), m


def test_the_committed_table2_points_are_found_by_the_command_that_made_them():
    """docs/results/table2's points (both full methods and their variants, every seed committed)
    keep their names: a method field added since (``turn_lock``, say) must leave the digest of
    every method that does not set it as it was, or the ablation would silently run them again."""
    import pathlib

    from envs.config import preset
    from envs.env import SocialNavEnv
    from experiments.methods import resolve
    from experiments.points import fingerprint, point_path
    from sncore.variants import ABLATIONS

    folder = pathlib.Path(__file__).resolve().parents[1] / "docs/results/table2/points"
    env = SocialNavEnv(preset("socialnav_map"))
    fp = fingerprint(env, 1000)
    for base in ("socialnav_map", "socialnav_map/released"):
        for m in [base, *(f"{base}/{a}" for a in ABLATIONS)]:
            for seed in (0, 1):
                assert point_path(folder, m, seed, fp + resolve(m).digest(env)).exists(), (m, seed)
    # a method that sets the new field is another point, by its switch or by a setting
    assert resolve("socialnav_map/no_turn_lock").digest(env) != resolve("socialnav_map").digest(env)
    assert resolve("socialnav_map", {"turn_lock": False}).digest(env) == resolve("socialnav_map/no_turn_lock").digest(env)


def test_socialnav_map_plus_is_the_method_its_turning_measurements_chose(monkeypatch):
    """SocialNav-Map+'s definition is the one measured on the development seeds (the committed
    points of docs/results/dev-turning carry its digest) and ``socialnav_map_plus/locked`` is the
    method as first shipped (its Table I points, written before the turning switches, load under
    that name): a change to either definition would silently leave the documented numbers behind."""
    import pathlib

    from envs.config import preset
    from envs.env import SocialNavEnv
    from experiments.methods import resolve
    from experiments.points import fingerprint, point_path

    root = pathlib.Path(__file__).resolve().parents[1] / "docs/results"
    env = SocialNavEnv(preset("socialnav_map"))
    fp = fingerprint(env, 512)
    for seed, methods in ((100, ("socialnav_map_plus/locked", "socialnav_map_plus/no_turn_toward",
                                 "socialnav_map_plus/turn_lock", "socialnav_map_plus")),
                          (101, ("socialnav_map_plus/locked", "socialnav_map_plus"))):
        for m in methods:
            assert point_path(root / f"dev-turning/seed{seed}/points", m, seed,
                              fp + resolve(m).digest(env)).exists(), (m, seed)
    fp = fingerprint(env, 1000)
    for seed in (0, 1, 2):
        m = "socialnav_map_plus/locked"
        assert point_path(root / "table1_socialnav_map/points", m, seed, fp + resolve(m).digest(env)).exists(), seed
    assert resolve("socialnav_map_plus").digest(env) != resolve("socialnav_map_plus/locked").digest(env)
    # the replayed crowds' and the no-humans rows (other environments, the CLI's own flags, with
    # the paths as the commands gave them: relative to the project root)
    monkeypatch.chdir(root.parent.parent)
    from experiments.cli import build_parser
    from experiments.flags import build_env

    # (one replayed scene and the presets' rows: a replayed scene takes seconds to build, a map file more)
    rows = {"replay-plus/zara1": ["--scenario", "ethucy:envs/data/ethucy/zara1", "--episodes", "500"],
            "nohumans-plans/apartments": ["--humans", "0", "--episodes", "1000"],
            "nohumans-plans/buildings": ["--scenario", "buildings", "--humans", "0", "--episodes", "500"]}
    for folder, flags in rows.items():
        args = build_parser().parse_args(["evaluate", *flags])
        env = build_env(args)
        fp = fingerprint(env, args.episodes)
        for m in ("socialnav_map_plus", "socialnav_map_plus/locked"):
            assert point_path(root / folder / "points", m, 0, fp + resolve(m).digest(env)).exists(), (folder, m)


def test_every_switch_variant_is_its_method_with_exactly_its_switch():
    """Each ablation and switch variant (Table II's, SocialNav-Map+'s, the turning rows) differs
    from its full method in exactly the fields it is named for, set to the value its name says
    (written out here, not read from the code's tables), and the full method holds the other value."""
    table2 = {"no_intermediate_goal": {"intermediate_goal": False}, "no_history": {"history_prediction": False},
              "no_orientation": {"orientation_prediction": False}, "no_fusion": {"fusion": False},
              "no_dynamic_obstacles": {"dynamic_obstacles": False}}
    want = {f"{b}/{a}": (b, sw) for b in ("socialnav_map", "socialnav_map/released") for a, sw in table2.items()}
    want.update({
        "socialnav_map_plus/no_safety": ("socialnav_map_plus", {"safety": False}),
        "socialnav_map_plus/no_velocity": ("socialnav_map_plus", {"velocity_predictor": False}),
        "socialnav_map_plus/turn_lock": ("socialnav_map_plus", {"turn_lock": True}),
        "socialnav_map_plus/no_turn_toward": ("socialnav_map_plus", {"safe_turn_toward": False}),
        "socialnav_map_plus/locked": ("socialnav_map_plus", {"turn_lock": True, "safe_turn_toward": False}),
        "socialnav_map/velocity": ("socialnav_map", {"velocity_predictor": True}),
        "socialnav_map/no_turn_lock": ("socialnav_map", {"turn_lock": False}),
    })
    assert set(want) <= set(variants.VARIANTS)
    for bad in ("socialnav_map/no_such_switch", "socialnav"):  # refused in one line that lists the names
        for fn in (variants.variant_hyper, variants.variant_shapes, lambda v: variants.config(PCFG, v)):
            with pytest.raises(ValueError, match=rf"^unknown variant '{bad}'; allowed: \[.*'socialnav_map/velocity'.*\]$"):
                fn(bad)
    for name, (base, switch) in want.items():
        v, full = variants.variant_hyper(name), variants.variant_hyper(base)
        diff = {k: bool(getattr(v, k)) for k in Hyper.__dataclass_fields__ if getattr(v, k) != getattr(full, k)}
        assert diff == switch, name
        assert variants.variant_shapes(name) == variants.variant_shapes(base), name


def _marks_rule(agent, heading, width, released):
    """The collision-mark rule built in NumPy: per row ahead (0.20, 0.225, 0.25 m; the released
    rule's 0.20 and 0.25), 2 * width + 1 offsets across the heading, each point rounded to its
    cell (float32, half to even), the points off the map dropped: a set of (row, col)."""
    M, res = PCFG.map_cells, PCFG.resolution_m
    agent = np.asarray(agent, np.float32)
    d = np.array([np.cos(heading), np.sin(heading)], np.float32)
    n = np.array([-d[1], d[0]], np.float32)
    cells = set()
    for a in ((0.20, 0.25) if released else (0.20, 0.225, 0.25)):
        for lat in range(-width, width + 1):
            c, r = np.round(agent + np.float32(a / res) * d + np.float32(lat) * n).astype(int)
            if 0 <= c < M and 0 <= r < M:
                cells.add((r, c))
    return cells


def _marks(agent, heading, width, released):
    M = PCFG.map_cells
    m = snm.mark_collision(jnp.zeros((M, M), bool), jnp.asarray(agent, jnp.float32), heading, width, PCFG,
                           jnp.bool_(released))
    return set(zip(*np.nonzero(np.asarray(m))))


@pytest.mark.parametrize("heading", [0.8, 1.3, 2.2, -0.7])
def test_collision_marks_off_the_axes_match_the_rule_cell_by_cell(heading):
    """Off the axes the three rows (0.20, 0.225, 0.25 m ahead; the released rule's 0.20 and 0.25)
    land on different cells: the marks equal the rule built in NumPy, cell by cell."""
    agent = (100.3, 120.6)
    for width in (1, 4):
        for released in (False, True):
            assert _marks(agent, heading, width, released) == _marks_rule(agent, heading, width, released)
    assert _marks_rule(agent, heading, 4, False) > _marks_rule(agent, heading, 4, True)  # the middle row adds cells


def test_collision_marks_at_the_map_edge_keep_row_and_column_0_and_drop_what_falls_off():
    """Facing an edge from 4.2 cells away: the 0.20 m row lands on column (or row) 0 and is
    kept, the 0.25 m row falls off the map and is dropped; from 1.2 cells away every mark falls
    off (none is clipped onto the edge)."""
    M = PCFG.map_cells
    for gap, some in ((4.2, True), (1.2, False)):
        for agent, heading in (((gap, 120.0), math.pi), ((120.0, gap), -math.pi / 2),
                               ((M - 1 - gap, 120.0), 0.0), ((120.0, M - 1 - gap), math.pi / 2)):
            want = _marks_rule(agent, heading, 2, False)
            assert bool(want) == some and len(want) < 3 * 5
            assert _marks(agent, heading, 2, False) == want, (agent, heading)
    # off the axis near the far edge: points that round to index M are off the map too
    agent = (M - 4.7, 120.3)
    want = _marks_rule(agent, 0.4, 2, False)
    assert want and _marks(agent, 0.4, 2, False) == want
