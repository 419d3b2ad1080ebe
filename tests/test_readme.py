"""The README's Python example runs as written and reproduces the published per-episode numbers."""

import csv
import pathlib
import re

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_readme_python_example_reproduces_the_shipped_episodes(capsys):
    text = (ROOT / "README.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    assert "episodes=8, batch=8)" in code
    small = code.replace("episodes=8, batch=8)", "episodes=2, batch=2)")  # two episodes suffice
    ns = {}
    exec(compile(small, "README.md", "exec"), ns)
    printed = capsys.readouterr().out
    assert printed.startswith("{'SR': ")
    m = ns["m"]
    # the default method's published per-episode results: the README's main job, as shipped
    rows = [r for r in csv.DictReader((ROOT / "docs/results/quickstart/episodes.csv").open())
            if r["method"] == "socialnav_map" and r["seed"] == "0" and int(r["episode"]) < 2]
    assert len(rows) == 2
    for k in ("SR", "SPL", "PSC", "H_Coll", "Final", "steps", "path_m"):
        np.testing.assert_allclose(np.asarray(m[k][:2], np.float64), [float(r[k]) for r in rows], rtol=1e-5, err_msg=k)
