"""The statistics every table quotes, against independent computations and hand-made cases."""

import math

import numpy as np
import pytest

from experiments import stats


def _boot_loop(x, seed_of, n, rng):
    """Bootstrap means resampling episodes within each seed, one resample at a time."""
    out = np.empty(n)
    groups = [np.nonzero(seed_of == s)[0] for s in np.unique(seed_of)]
    for i in range(n):
        out[i] = np.concatenate([x[g][rng.integers(0, len(g), len(g))] for g in groups]).mean()
    return out


def test_summarise_against_numpy_and_an_independent_bootstrap():
    rng = np.random.default_rng(7)
    seed_of = np.repeat([0, 1, 2], 200)
    x = (rng.random(600) < np.repeat([0.05, 0.5, 0.95], 200)).astype(float)  # three very different seeds
    s = stats.summarise(x, seed_of)
    assert s["mean"] == pytest.approx(x.mean()) and s["std"] == pytest.approx(x.std(ddof=1))
    half = 1.96 * x.std(ddof=1) / math.sqrt(600)
    assert s["ci95"] == pytest.approx([x.mean() - half, x.mean() + half])
    assert s["seed_means"] == pytest.approx([x[:200].mean(), x[200:400].mean(), x[400:].mean()])
    assert s["seed_std"] == pytest.approx(np.std(s["seed_means"], ddof=1))
    ref = _boot_loop(x, seed_of, 4000, np.random.default_rng(99))
    lo, hi = np.percentile(ref, [2.5, 97.5])
    assert s["boot95"][0] == pytest.approx(lo, abs=0.004) and s["boot95"][1] == pytest.approx(hi, abs=0.004)
    # resampling within seeds: narrower than pooling (theory: sqrt(0.115 / 0.25) = 0.68)
    pooled = _boot_loop(x, np.zeros(600, int), 4000, np.random.default_rng(5))
    assert (hi - lo) < 0.8 * np.subtract(*np.percentile(pooled, [97.5, 2.5]))


def test_paired_difference_hand_case_with_a_known_p_value():
    n = 400
    e = np.random.default_rng(3).normal(size=n)
    e = (e - e.mean()) / e.std(ddof=1)  # mean 0, sd 1 exactly
    b = np.random.default_rng(4).random(n)
    a = b + e + 1.96 / math.sqrt(n)  # mean difference / se = 1.96 exactly
    d = stats.paired(a, b, np.zeros(n, int))
    assert d["mean"] == pytest.approx(1.96 / math.sqrt(n))
    assert d["p"] == pytest.approx(0.04999579, abs=1e-6)  # two-sided normal tail at 1.96
    assert d["ci95"] == pytest.approx([0.0, 2 * 1.96 / math.sqrt(n)], abs=1e-12)
    ref = _boot_loop(a - b, np.zeros(n, int), 4000, np.random.default_rng(8))
    assert d["boot95"] == pytest.approx(list(np.percentile(ref, [2.5, 97.5])), abs=0.01)
    same = stats.paired(b, b, np.zeros(n, int))
    assert same["p"] == 1.0 and same["mean"] == 0.0 and same["ci95"] == [0.0, 0.0]
    shifted = stats.paired(b + 0.1, b, np.zeros(n, int))  # a constant difference: certain
    assert shifted["p"] == 0.0 and shifted["mean"] == pytest.approx(0.1)
    exact = stats.paired(np.full(n, 0.5), np.full(n, 0.25), np.zeros(n, int))  # exactly constant: se 0
    assert exact["p"] == 0.0 and exact["ci95"] == [0.25, 0.25]
    # the interval is the 2.5th and 97.5th percentile of the within-seed bootstrap, exactly
    boot = stats.bootstrap_means(a - b, np.zeros(n, int))
    assert d["boot95"] == [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))]


def test_paired_difference_of_one_and_two_episodes():
    """One episode: no spread to estimate, so the interval is the point (never NaN); two episodes:
    the sample sd with ddof 1."""
    one = stats.paired([0.75], [0.25], [0])
    assert one["mean"] == 0.5 and one["ci95"] == [0.5, 0.5] and one["p"] == 0.0
    two = stats.paired([1.0, 0.0], [0.0, 0.0], [0, 0])  # differences 1, 0: sd sqrt(0.5), se 0.5
    assert two["ci95"] == pytest.approx([0.5 - 1.96 * 0.5, 0.5 + 1.96 * 0.5])
    assert two["p"] == pytest.approx(math.erfc(1.0 / math.sqrt(2.0)))


def test_summarise_of_one_and_two_episodes_and_seeds():
    """One episode: std 0 and the interval the point (never NaN); two: ddof 1. One seed: seed_std
    0; two seeds: the sample sd of their means. The bootstrap interval is its 2.5 / 97.5 percentile."""
    one = stats.summarise([0.5], [0])
    assert one["std"] == 0.0 and one["ci95"] == [0.5, 0.5] and one["seed_std"] == 0.0
    two = stats.summarise([1.0, 0.0], [0, 0])
    assert two["std"] == pytest.approx(math.sqrt(0.5))
    assert two["ci95"] == pytest.approx([0.5 - 1.96 * math.sqrt(0.5) / math.sqrt(2), 0.5 + 1.96 * math.sqrt(0.5) / math.sqrt(2)])
    seeds = stats.summarise([1.0, 1.0, 0.0, 0.0], [0, 0, 1, 1])
    assert seeds["seed_means"] == [1.0, 0.0] and seeds["seed_std"] == pytest.approx(math.sqrt(0.5))
    x, seed_of = np.random.default_rng(1).random(50), np.zeros(50, int)
    boot = stats.bootstrap_means(x, seed_of)
    assert stats.summarise(x, seed_of)["boot95"] == [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))]
