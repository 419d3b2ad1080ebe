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


def test_float32_episode_metrics_are_summarised_in_float64():
    """The simulator's per-episode values are float32; the means, spreads, intervals and p-values
    must be those of their float64 values (a float32 sum of 3,000 Final values is off in the 7th
    digit, which a paired difference of two close methods would carry into its p-value)."""
    rng = np.random.default_rng(8)
    a = rng.uniform(0, 1, 3000).astype(np.float32)
    b = (a + rng.normal(0.003, 0.05, 3000)).astype(np.float32)
    seed_of = np.repeat(np.arange(3), 1000)
    s32, s64 = stats.summarise(a, seed_of), stats.summarise(a.astype(np.float64), seed_of)
    p32, p64 = stats.paired(a, b, seed_of), stats.paired(a.astype(np.float64), b.astype(np.float64), seed_of)
    for got, want in ((s32, s64), (p32, p64)):
        for k, v in want.items():
            np.testing.assert_allclose(got[k], v, rtol=1e-13, atol=0, err_msg=k)
    assert p64["mean"] == float(np.mean(a.astype(np.float64) - b.astype(np.float64)))


def _hand_summary():
    """Two methods with hand-picked values (fractions), the second paired with the first."""
    def m(mean, sd, lo, hi):
        return {"mean": mean, "seed_std": sd, "boot95": [lo, hi]}

    a = {k: m(v, 0.01, v - 0.02, v + 0.03) for k, v in zip(stats.METRICS, [0.5, 0.4567, 0.9, 0.25, 0.61234])}
    b = {k: m(v, 0.0, v - 0.01, v + 0.01) for k, v in zip(stats.METRICS, [0.125, 0.1, 0.8, 0.75, 0.3])}
    b["paired_vs"] = {"a_x": {k: {"mean": -0.375 if k == "SR" else 0.5, "boot95": [-0.4, -0.35] if k == "SR" else
                                  [0.25, 0.75], "p": 0.000123 if k == "SR" else 0.5} for k in stats.METRICS}}
    return {"a_x": a, "b&c%": b}


def test_tables_print_the_hand_made_summary_in_the_papers_columns():
    s = _hand_summary()
    head = "| method | SR | SPL | PSC | H-Coll | Final |\n|---|---|---|---|---|---|"
    assert stats.markdown_table(s) == (head + "\n| a_x | 50.00 | 45.67 | 90.00 | 25.00 | 61.23 |"
                                       "\n| b&c% | 12.50 | 10.00 | 80.00 | 75.00 | 30.00 |")
    assert stats.markdown_table(s, seeds=2).splitlines()[2] == \
        "| a_x | 50.00 ± 1.00 | 45.67 ± 1.00 | 90.00 ± 1.00 | 25.00 ± 1.00 | 61.23 ± 1.00 |"
    assert stats.intervals_table(s) == ("95% bootstrap intervals over episodes (x100):\n\n" + head +
                                        "\n| a_x | [48.0, 53.0] | [43.7, 48.7] | [88.0, 93.0] | [23.0, 28.0] | [59.2, 64.2] |"
                                        "\n| b&c% | [11.5, 13.5] | [9.0, 11.0] | [79.0, 81.0] | [74.0, 76.0] | [29.0, 31.0] |")
    pair = "+50.00 [+25.00, +75.00] p=0.5"
    assert stats.paired_table(s, "a_x") == (
        "Paired difference from a_x (same episodes, x100, [95% bootstrap interval], p):\n\n" + head +
        f"\n| b&c% | -37.50 [-40.00, -35.00] p=0.00012 | {pair} | {pair} | {pair} | {pair} |")
    tex = stats.latex_table(s, seeds=1, caption="Table_1 & 50%").splitlines()
    assert tex[:6] == [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{lccccc}", r"\toprule",
                       r"Method & SR $\uparrow$ & SPL $\uparrow$ & PSC $\uparrow$ & H-Coll $\downarrow$ & Final $\uparrow$ \\",
                       r"\midrule"]
    assert tex[6:] == [r"a\_x & 50.00 & 45.67 & 90.00 & 25.00 & 61.23 \\", r"b\&c\% & 12.50 & 10.00 & 80.00 & 75.00 & 30.00 \\",
                       r"\bottomrule", r"\end{tabular}", r"\caption{Table\_1 \& 50\%}", r"\end{table}"]
    assert stats.latex_table(s, seeds=2).splitlines()[6] == \
        r"a\_x & 50.00 $\pm$ 1.00 & 45.67 $\pm$ 1.00 & 90.00 $\pm$ 1.00 & 25.00 $\pm$ 1.00 & 61.23 $\pm$ 1.00 \\"
    default = stats.latex_table(s)  # one seed, no caption
    assert "caption" not in default and default.endswith("\\end{table}\n") and default.splitlines()[6] == tex[6]
    assert stats._tex_escape("a\\b") == r"a\textbackslash{}b"
