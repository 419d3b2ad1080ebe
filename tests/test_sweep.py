"""The sweep's analysis helpers on hand-built grids with known answers (no simulation)."""

import numpy as np
import pytest

from experiments import sweep
from experiments.stats import METRICS


def _grid(finals):
    """{(r, alpha): per-episode metrics} with the given Final arrays (other metrics zero)."""
    return {p: {k: (np.asarray(f, np.float64) if k == "Final" else np.zeros(len(f))) for k in METRICS}
            for p, f in finals.items()}


def test_alpha_effect_pairs_the_row_ends_counts_the_episodes_that_differ_and_skips_open_rows():
    a = np.array([0.5, 0.7, 0.2, 0.9, 0.4, 0.6])
    d = np.array([0.1, -0.2, 0.0, 0.0, 0.1, 0.2])  # the alpha-1 point minus the alpha-0 point
    pts = _grid({(0.1, 0.0): a, (0.1, 0.5): a + np.where(np.arange(6) == 2, 0.5, 0.0), (0.1, 1.0): a + d,
                 (0.2, 0.0): a, (0.2, 1.0): a,  # a flat row: nothing differs
                 (0.3, 0.5): a})  # no alpha 0 or 1: left out
    rows = sweep.alpha_effect(pts)
    assert [r["r_human"] for r in rows] == [0.1, 0.2]
    r1, r2 = rows
    half = 1.96 * d.std(ddof=1) / np.sqrt(d.size)
    np.testing.assert_allclose([r1["paired"]["mean"], *r1["paired"]["ci95"]], [d.mean(), d.mean() - half, d.mean() + half],
                               atol=1e-12)
    assert r1["alphas"] == 3
    lo_b, hi_b = r1["paired"]["boot95"]  # one seed: the bootstrap resamples all six episodes
    assert lo_b < d.mean() < hi_b
    # episodes 0, 1, 4, 5 change at alpha 1 (d != 0), episode 2 only at alpha 0.5, episode 3 never;
    # the row's highest mean is inside it (alpha 0.5), so the spread is not the ends' difference
    assert r1["episodes_differ"] == 5
    means = [a.mean(), a.mean() + 0.5 / 6, (a + d).mean()]
    assert r1["spread"] == pytest.approx(max(means) - min(means), abs=1e-12)
    assert r2["episodes_differ"] == 0 and r2["spread"] == 0.0 and r2["paired"]["mean"] == 0.0
    assert r2["paired"]["p"] == 1.0
    # the other end of the axis and another metric
    lo = sweep.alpha_effect(pts, lo=0.5, hi=1.0)
    assert [r["r_human"] for r in lo] == [0.1]
    assert lo[0]["paired"]["mean"] == pytest.approx((d - np.where(np.arange(6) == 2, 0.5, 0.0)).mean(), abs=1e-12)
    assert sweep.alpha_effect(pts, metric="SR")[0]["episodes_differ"] == 0


def test_compare_heatmaps_share_one_colour_scale_and_mark_each_grids_best():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rs, als = [0.1, 0.2], [0.0, 0.5, 1.0]
    g1 = [{"r_human": r, "alpha": a, "Final": 0.5 + r + 0.1 * a} for r in rs for a in als]
    g2 = [{"r_human": 0.1, "alpha": 0.5, "Final": 0.9}]  # one point: the rest blank
    fig = sweep.compare_heatmaps({"one": g1, "two": g2}, rs, als)
    ims = [ax.images[0] for ax in fig.axes if ax.images]
    assert len(ims) == 2
    for im in ims:
        assert im.get_clim() == pytest.approx((60.0, 90.0))  # min of g1, max of g2
    Z2 = np.asarray(ims[1].get_array().filled(np.nan))
    assert np.isnan(Z2).sum() == 5 and Z2[0, 1] == pytest.approx(90.0)
    stars = [[l for l in ax.lines if l.get_marker() == "*"][0] for ax in fig.axes if ax.images]
    assert (stars[0].get_xdata()[0], stars[0].get_ydata()[0]) == (1.0, 0.2)
    assert (stars[1].get_xdata()[0], stars[1].get_ydata()[0]) == (0.5, 0.1)
    plt.close(fig)
