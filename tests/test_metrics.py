"""The benchmark's per-episode metrics and their aggregation, on hand-made episodes with known values."""

import math

import numpy as np
import pytest

from envs.metrics import aggregate, episode_metrics, final_score


def _four():
    return episode_metrics(success=np.array([1, 1, 0, 0]), collided=np.array([0, 0, 1, 0]),
                           geodesic_m=np.array([4.0, 4.0, 3.0, 2.0]), path_m=np.array([4.0, 8.0, 1.0, 9.0]),
                           steps=np.array([20, 40, 5, 0]), psc_steps=np.array([10, 40, 0, 0]),
                           has_humans=np.array([True, True, True, False]),
                           min_human_m=np.array([0.8, 2.0, 0.4, np.inf]), bumps=np.array([0, 3, 1, 0]))


def test_metrics_hand_made():
    m = _four()
    np.testing.assert_allclose(m["SR"], [1, 1, 0, 0])
    np.testing.assert_allclose(m["H_Coll"], [0, 0, 1, 0])
    np.testing.assert_allclose(m["SPL"], [1.0, 0.5, 0.0, 0.0])  # success x l / max(l, p)
    np.testing.assert_allclose(m["PSC"], [0.5, 1.0, 0.0, 1.0])  # no humans: 1
    np.testing.assert_allclose(m["Final"], [0.4 + 0.2 + 0.1 + 0.2, 0.4 + 0.1 + 0.2 + 0.2, 0.0, 0.2 + 0.2])
    np.testing.assert_allclose(m["path_m"], [4.0, 8.0, 1.0, 9.0])
    np.testing.assert_allclose(m["steps"], [20, 40, 5, 1])  # at least one step: PSC never divides by 0
    np.testing.assert_allclose(m["min_human_m"], [0.8, 2.0, 0.4, np.inf])
    np.testing.assert_allclose(m["wall_bumps"], [0, 3, 1, 0])
    assert all(np.asarray(v).dtype == np.float32 for v in m.values())


def test_spl_takes_the_longer_of_path_and_geodesic_and_survives_zero_lengths():
    m = episode_metrics(success=np.array([1, 1, 1, 1]), collided=np.zeros(4), geodesic_m=np.array([4.0, 2.0, 0.0, 0.5]),
                        path_m=np.array([3.0, 8.0, 0.0, 0.8]), steps=np.full(4, 5), psc_steps=np.full(4, 5),
                        has_humans=np.ones(4, bool), min_human_m=np.ones(4), bumps=np.zeros(4))
    # a path shorter than l (noise) is capped at 1; lengths under 1 m are not floored
    np.testing.assert_allclose(m["SPL"], [1.0, 0.25, 0.0, 0.625], rtol=1e-6)


def test_final_is_the_papers_weighting():
    assert final_score(1.0, 0.0, 0.0, 1.0) == pytest.approx(0.4)
    assert final_score(0.0, 1.0, 0.0, 1.0) == pytest.approx(0.2)
    assert final_score(0.0, 0.0, 1.0, 1.0) == pytest.approx(0.2)
    assert final_score(0.0, 0.0, 0.0, 0.0) == pytest.approx(0.2)
    assert final_score(0.5, 0.25, 0.75, 0.5) == pytest.approx(0.4 * 0.5 + 0.2 * 0.25 + 0.2 * 0.75 + 0.2 * 0.5)


def test_aggregate_against_numpy_and_drops_only_non_finite_values():
    x = np.array([0.2, 0.4, 0.9, np.inf, 0.5, np.nan], np.float32)
    agg = aggregate({"v": x, "one": np.array([0.3]), "none": np.array([np.inf]), "two": np.array([0.2, 0.6])})
    assert agg["two"]["std"] == pytest.approx(math.sqrt(0.08), rel=1e-12)
    f = x[np.isfinite(x)].astype(np.float64)
    mean, std = f.mean(), f.std(ddof=1)
    assert agg["v"]["mean"] == pytest.approx(mean, rel=1e-12)
    assert agg["v"]["std"] == pytest.approx(std, rel=1e-12)
    half = 1.96 * std / math.sqrt(4)
    np.testing.assert_allclose(agg["v"]["ci95"], [mean - half, mean + half], rtol=1e-12)
    assert agg["one"] == {"mean": pytest.approx(0.3), "std": 0.0, "ci95": [pytest.approx(0.3), pytest.approx(0.3)]}
    assert math.isnan(agg["none"]["mean"]) and agg["none"]["std"] == 0.0


def test_disturbance_measures_pass_through_only_when_given():
    """The reactive crowds' disturbance (m) is reported as given, per episode, and absent for
    humans that ignore the robot (no column of zeros that a table would average)."""
    base = dict(success=np.array([1, 0]), collided=np.array([0, 1]), geodesic_m=np.array([4.0, 3.0]),
                path_m=np.array([4.0, 1.0]), steps=np.array([20, 5]), psc_steps=np.array([10, 0]),
                has_humans=np.array([True, True]), min_human_m=np.array([0.8, 0.4]), bumps=np.array([0, 1]))
    plain = episode_metrics(**base)
    assert "H_dev_m" not in plain and "H_extra_m" not in plain
    m = episode_metrics(**base, human_deviation_m=np.array([0.25, 1.5]), human_extra_path_m=np.array([0.0, 2.75]))
    np.testing.assert_array_equal(m["H_dev_m"], np.array([0.25, 1.5], np.float32))
    np.testing.assert_array_equal(m["H_extra_m"], np.array([0.0, 2.75], np.float32))
    assert m["H_dev_m"].dtype == np.float32 and m["H_extra_m"].dtype == np.float32
    np.testing.assert_array_equal(m["Final"], plain["Final"])  # the benchmark's metrics unchanged
