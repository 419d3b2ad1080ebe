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
