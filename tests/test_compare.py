"""snmap compare: two runs of the same episodes paired row by row (no simulation)."""

import csv
import json
import math
import statistics

import numpy as np
import pytest

from experiments.cli import main
from experiments.compare import compare, config_differences, draw_differences
from experiments.results import load_results as load_run

COLS = ["method", "seed", "episode", "SR", "SPL", "PSC", "H_Coll", "Final", "path_m", "steps", "min_human_m",
        "wall_bumps", "redraws"]


def _write(folder, rows, config):
    folder.mkdir(parents=True)
    with open(folder / "episodes.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLS)
        w.writerows(rows)
    (folder / "results.json").write_text(json.dumps({"preset": "socialnav_map", "scenario": {"config": config}}))


def _runs(tmp_path):
    """Base: 2 methods x seeds 0, 1 x 6 episodes; other: the same keys with known changes, one
    episode redrawn otherwise, one missing, one without humans (min_human_m inf on both sides)."""
    rng = np.random.default_rng(0)
    base, other, want = [], [], {}
    for m in ("astar", "orca"):
        for s in (0, 1):
            for e in range(6):
                sr = int(rng.random() < 0.5)
                coll = 1 - sr
                fin = float(rng.random())
                mh = math.inf if (s, e) == (1, 5) else float(rng.uniform(0.3, 2.0))
                base.append([m, s, e, sr, 0.8 * sr, 0.9, coll, fin, 5.0 + e, 40 + e, mh, 0, 0])
                if (s, e) == (0, 5):
                    continue  # not in the other run
                d = 0.1 * (e + 1) if m == "astar" else -0.05
                redraw = 1 if (m, s, e) == ("orca", 1, 2) else 0
                other.append([m, s, e, 1 - sr if e == 0 else sr, 0.8 * sr, 0.9, coll, fin + d, 5.0 + e + 1, 40 + e,
                              mh + 0.1, 0, redraw])
                if not redraw:
                    want.setdefault(m, []).append((s, fin + d - fin, (1 - sr if e == 0 else sr) - sr))
    hum = {"avoidance": "repel", "radius_m": 0.3}
    _write(tmp_path / "a", base, {"humans": hum, "observe": "oracle"})
    _write(tmp_path / "b", other, {"humans": dict(hum, avoidance="social_force"), "observe": "oracle"})
    return want


def test_pairs_the_shared_episodes_with_the_same_redraws_against_numpy(tmp_path):
    want = _runs(tmp_path)
    (a, _), (b, _) = load_run(tmp_path / "a"), load_run(tmp_path / "b")
    res = compare(a, b)
    assert list(res) == ["astar", "orca"]
    for m in ("astar", "orca"):
        r = res[m]
        d_final = [float(w[1]) for w in want[m]]
        d_sr = [float(w[2]) for w in want[m]]
        n = len(d_final)
        assert r["episodes"] == n == (11 if m == "astar" else 10)
        assert r["left_out"] == (0 if m == "astar" else 1) and r["seeds"] == [0, 1]
        got = r["paired"]["Final"]
        assert got["mean"] == pytest.approx(statistics.fmean(d_final), abs=1e-12)
        half = 1.96 * statistics.stdev(d_final) / math.sqrt(n)
        assert got["ci95"] == pytest.approx([statistics.fmean(d_final) - half, statistics.fmean(d_final) + half], abs=1e-12)
        assert r["paired"]["SR"]["mean"] == pytest.approx(statistics.fmean(d_sr), abs=1e-12)
        # a paired test against the normal distribution, computed independently
        z = abs(statistics.fmean(d_sr)) / (statistics.stdev(d_sr) / math.sqrt(n)) if statistics.stdev(d_sr) > 0 else None
        if z is not None:
            assert r["paired"]["SR"]["p"] == pytest.approx(2 * (1 - statistics.NormalDist().cdf(z)), rel=1e-9)
        assert r["paired"]["path_m"]["mean"] == pytest.approx(1.0) and r["paired"]["steps"]["mean"] == 0.0
        # min_human_m: the episode without humans (inf on both sides) is left out of that column only
        assert r["paired"]["min_human_m"]["n"] == n - 1 and r["paired"]["min_human_m"]["mean"] == pytest.approx(0.1)
        assert r["base"]["Final"] + r["paired"]["Final"]["mean"] == pytest.approx(r["other"]["Final"])


def test_configuration_differences_are_named_and_the_drawing_ones_flagged():
    a = {"preset": "socialnav_map", "humans": {"avoidance": "repel", "area_per_human_m2": 40.0}, "observe": "oracle"}
    b = {"preset": "socialnav_map", "humans": {"avoidance": "orca", "area_per_human_m2": 35.0}, "observe": "fov",
         "obs_noise": {"detect_prob": 0.9}}
    diffs = config_differences(a, b)
    assert [k for k, _, _ in diffs] == ["humans.area_per_human_m2", "humans.avoidance", "obs_noise", "observe"]
    assert ("humans.avoidance", "repel", "orca") in diffs
    # only the human count changes what a key draws; a field one run does not record is not flagged
    assert draw_differences(diffs) == ["humans.area_per_human_m2"]
    assert draw_differences(config_differences({"observe": "oracle"}, {"observe": "fov"})) == []
    assert draw_differences(config_differences({"humans": {}}, {"humans": {"max_humans": 6}})) == []
    assert draw_differences(config_differences({"scene": {"size_m": 6.4}}, {"scene": {"size_m": 12.8}})) == ["scene.size_m"]


def test_cli_writes_json_and_markdown_and_refuses_bad_input_in_one_line(tmp_path, capsys):
    _runs(tmp_path)
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--methods", "orca", "--out",
                 str(tmp_path / "c")]) == 0
    out = capsys.readouterr().out
    assert "`humans.avoidance` 'repel' -> 'social_force'" in out and "Not the same episodes" not in out
    doc = json.loads((tmp_path / "c" / "compare.json").read_text())
    assert list(doc["methods"]) == ["orca"] and doc["methods"]["orca"]["episodes"] == 10
    assert doc["differences"] == [{"field": "humans.avoidance", "base": "repel", "other": "social_force"}]
    assert (tmp_path / "c" / "compare.md").read_text() == out
    for argv, msg in [([str(tmp_path / "a"), str(tmp_path / "none")], "none: no episodes.csv"),
                      ([str(tmp_path / "a"), str(tmp_path / "b"), "--methods", "ppo"],
                       "'ppo' is not in the base run (it has ['astar', 'orca'])")]:
        assert main(["compare"] + argv) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "episodes.csv").write_text("method,seed,episode,SR\nastar,0,0,1\n")
    assert main(["compare", str(tmp_path / "a"), str(bad)]) == 2
    assert "missing column(s) ['SPL', 'PSC', 'H_Coll', 'Final']" in capsys.readouterr().err
