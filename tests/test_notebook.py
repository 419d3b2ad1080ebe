"""notebooks/explore.ipynb runs top to bottom with small settings (every code cell, in order)."""

import json
import pathlib

NB = pathlib.Path(__file__).resolve().parents[1] / "notebooks" / "explore.ipynb"


def test_explore_notebook_runs(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    monkeypatch.setenv("SNMAP_NB_EPISODES", "3")
    monkeypatch.setenv("SNMAP_NB_PRESET", "fast_crowd")  # short episodes
    cells = [c for c in json.loads(NB.read_text())["cells"] if c["cell_type"] == "code"]
    assert len(cells) >= 5
    ns = {"__name__": "__notebook__"}
    for i, c in enumerate(cells):
        src = "".join(c["source"])
        exec(compile(src, f"{NB.name}[cell {i}]", "exec"), ns)  # a raising cell fails the test
    import numpy as np
    import pytest

    per, summary, finals, rec = ns["per"], ns["summary"], ns["finals"], ns["rec"]
    assert len(per["socialnav_map"]["Final"]) == 3 and len(finals) == 3
    for m in ("astar", "socialnav_map"):  # the table is the mean of the batch's episodes
        assert summary[m]["Final"]["mean"] == pytest.approx(float(np.mean(per[m]["Final"])))
    # the sweep's r_human = 0.25 point is the default policy: the same episodes, the same numbers
    assert finals[1] == pytest.approx(100 * float(np.mean(per["socialnav_map"]["Final"])), abs=1e-9)
    # the recorded episode (render's step loop) is episode 0 of the pool's batch
    for k in ("SR", "H_Coll", "Final", "steps"):
        assert rec["metrics"][k] == pytest.approx(float(per["socialnav_map"][k][0]), rel=1e-5), k


PAPER_NB = NB.parent / "paper_figures.ipynb"


def _run_cells(path):
    """Each code cell's printed text, the namespace and the figures drawn (the notebook's code, as
    notebooks/execute.py runs it)."""
    import contextlib
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ns, printed, figs = {"__name__": "__notebook__"}, [], 0
    for i, c in enumerate(c for c in json.loads(path.read_text())["cells"] if c["cell_type"] == "code"):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(compile("".join(c["source"]), f"{path.name}[cell {i}]", "exec"), ns)
        printed.append(buf.getvalue())
        figs += len(plt.get_fignums())
        plt.close("all")
    return ns, printed, figs


def test_paper_figures_notebook_recomputes_table2_from_the_episodes_and_ships_its_outputs(monkeypatch):
    import csv

    import numpy as np

    root = NB.parents[1]
    monkeypatch.chdir(root)  # the notebook's default: docs/results from the project root
    monkeypatch.delenv("SNMAP_RESULTS", raising=False)
    ns, printed, figs = _run_cells(PAPER_NB)
    # the shipped outputs are what the notebook prints on the shipped results (not stale)
    stored = ["".join("".join(o["text"]) for o in c["outputs"] if o.get("name") == "stdout")
              for c in json.loads(PAPER_NB.read_text())["cells"] if c["cell_type"] == "code"]
    assert printed == stored
    rep, csv_path = ns["rep"], root / "docs" / "results" / "table2" / "episodes.csv"
    if not csv_path.exists():
        assert rep == {}
        return
    assert rep and figs >= 1
    # an independent pairing: variant - full on the (seed, episode) rows both hold, from the CSV
    per = {}
    with csv_path.open() as f:
        for r in csv.DictReader(f):
            per.setdefault(r["method"], {})[(int(r["seed"]), int(r["episode"]))] = float(r["Final"])
    for full, r in rep.items():
        for row in ("no_intermediate_goal", "no_history", "no_orientation", "no_fusion", "no_dynamic_obstacles"):
            var = per[f"{full}/{row}"]
            keys = sorted(set(var) & set(per[full]))
            assert r["episodes"] == len(keys)
            d = np.array([var[k] - per[full][k] for k in keys])
            half = 1.96 * d.std(ddof=1) / np.sqrt(d.size)
            got = r["rows"][row]["paired"]["Final"]
            np.testing.assert_allclose([got["mean"], *got["ci95"]], [d.mean(), d.mean() - half, d.mean() + half],
                                       rtol=0, atol=1e-9)
            lo, hi = got["ci95"]
            want = ("unresolved" if lo <= 0 <= hi else
                    "reproduces" if (d.mean() > 0) == (r["rows"][row]["paper_diff_final"] > 0) else "contradicts")
            assert r["rows"][row]["verdict"] == want


def test_paper_figures_notebook_says_what_is_missing(tmp_path, monkeypatch):
    monkeypatch.setenv("SNMAP_RESULTS", str(tmp_path))
    ns, printed, figs = _run_cells(PAPER_NB)
    assert ns["rep"] == {} and ns["rows"] == [] and figs == 0
    assert "not run yet: snmap ablation" in printed[1] and "not run yet: snmap sweep" in printed[3]
    assert "not run yet: snmap sweep --set w_base=1.0 --set fusion_points=100" in printed[5]


def test_figure4_sweep_rows_recompute_from_the_points():
    """The shipped Figure 4 (docs/results/figure4): every row of sweep.csv is the mean of its
    point's per-episode results (same episodes at every point), and when the grid is complete it
    is the paper's 9 x 11 grid on at least 256 episodes a point; best.json names the best row."""
    import csv
    import itertools

    import numpy as np
    import pytest

    f4 = NB.parents[1] / "docs" / "results" / "figure4"
    if not (f4 / "sweep.csv").exists():  # (the grid is shipped only when complete)
        return
    rows = list(csv.DictReader((f4 / "sweep.csv").open()))
    grid = {(round(float(r["r_human"]), 4), round(float(r["alpha"]), 4)) for r in rows}
    want = {(round(0.10 + 0.05 * i, 4), round(0.1 * j, 4)) for i, j in itertools.product(range(9), range(11))}
    assert len(rows) == len(grid) == 99 and grid == want
    n = None
    for r in rows:
        with np.load(f4 / "points" / f"r{float(r['r_human']):.4f}_a{float(r['alpha']):.4f}.npz") as z:
            assert float(z["r_human"]) == float(r["r_human"]) and float(z["alpha"]) == float(r["alpha"])
            n = n or len(z["Final"])
            assert len(z["Final"]) == n >= 256
            for k in ("SR", "H_Coll", "Final"):
                assert float(r[k]) == float(f"{float(np.mean(z[k], dtype=np.float64)):.6g}"), k
    best = json.loads((f4 / "best.json").read_text())
    top = max(rows, key=lambda r: float(r["Final"]))
    assert best["best_metrics"]["Final"] == pytest.approx(float(top["Final"]), abs=1e-6)


def test_figure4_best_vs_paper_recomputes_from_its_two_points():
    """The shipped best-vs-paper re-run (docs/results/figure4/best_vs_paper): both points on the
    same >= 3,000 episodes, and best.json's paired differences are the mean and the normal 95%
    interval of the per-episode differences, recomputed here with numpy."""
    import numpy as np
    import pytest

    bvp = NB.parents[1] / "docs" / "results" / "figure4" / "best_vs_paper"
    if not (bvp / "best.json").exists():  # (shipped when both halves have run)
        return
    best = json.loads((bvp / "best.json").read_text())
    b, (pr, pa) = best["best"], best["paper_point"]
    with np.load(bvp / "points" / f"r{b['r_human']:.4f}_a{b['alpha']:.4f}.npz") as zb, \
            np.load(bvp / "points" / f"r{pr:.4f}_a{pa:.4f}.npz") as zp:
        for k in ("SR", "H_Coll", "Final"):
            d = zb[k].astype(np.float64) - zp[k].astype(np.float64)
            assert len(d) >= 3000
            got = best["paired_difference_from_paper_point"][k]
            half = 1.959964 * d.std(ddof=1) / np.sqrt(len(d))
            assert got["mean"] == pytest.approx(d.mean(), abs=1e-9), k
            assert got["ci95"] == pytest.approx([d.mean() - half, d.mean() + half], abs=1e-6), k
