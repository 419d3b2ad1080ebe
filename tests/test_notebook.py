"""notebooks/explore.ipynb runs top to bottom with small settings (every code cell, in order)."""

import json
import os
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
    assert len(ns["finals"]) == 3 and ns["summary"]["socialnav_map"]["Final"]["mean"] >= 0.0
    assert os.environ["SNMAP_NB_EPISODES"] == "3"
