"""Table II from an ablation's per-episode results: pairing, verdicts and the written files."""

import json
import zlib

import numpy as np
import pytest

from experiments import stats, table2

COLS = ["SR", "SPL", "PSC", "H_Coll", "Final"]


def _csv(finals: dict, n=40, seeds=(0, 1)):
    """An episodes.csv whose Final per (method, seed, episode) is finals[method](rng); other metrics 0."""
    lines = ["method,seed,episode," + ",".join(COLS)]
    for m, f in finals.items():
        # crc32, not hash(): str hashes change per process (PYTHONHASHSEED), and so did this test
        rng = np.random.default_rng(zlib.crc32(m.encode()))
        for s in seeds:
            for e in range(n):
                lines.append(f"{m},{s},{e},0,0,0,0,{f(rng, s, e):.6g}")
    return "\n".join(lines) + "\n"


def test_verdict_rule():
    res = lambda m, lo, hi: {"mean": m, "ci95": [lo, hi]}  # noqa: E731
    assert table2.verdict(res(-0.02, -0.03, -0.01), -2.06) == "reproduces"
    assert table2.verdict(res(0.02, 0.01, 0.03), -2.06) == "contradicts"
    assert table2.verdict(res(-0.02, -0.03, 0.001), -2.06) == "unresolved"
    assert table2.paper_diff("no_orientation") == pytest.approx(55.94 - 61.21)
    # an interval that touches 0 holds it; a paper difference of 0 has no sign to reproduce
    assert table2.verdict(res(0.02, 0.0, 0.04), 1.0) == "unresolved"
    assert table2.verdict(res(-0.02, -0.04, 0.0), -1.0) == "unresolved"
    assert table2.verdict(res(0.02, 0.01, 0.03), 0.0) == "unresolved"
    assert table2.verdict(res(0.02, 0.01, 0.03), 0.5) == "reproduces"


def test_report_pairs_each_variant_with_its_own_full_method_on_common_episodes():
    base = lambda rng, s, e: 0.5 + 0.01 * e  # noqa: E731
    finals = {"socialnav_map": base,
              "socialnav_map/no_intermediate_goal": lambda rng, s, e: base(rng, s, e) - 0.05,  # reproduces
              "socialnav_map/no_history": lambda rng, s, e: base(rng, s, e) + 0.05,  # contradicts
              # zero mean by construction, wide spread: the interval holds 0 whatever the draw
              "socialnav_map/no_orientation": lambda rng, s, e: base(rng, s, e) + 0.3 * (-1) ** e,  # unresolved
              "socialnav_map/no_fusion": lambda rng, s, e: base(rng, s, e) - 0.01 * (e % 3),
              "socialnav_map/no_dynamic_obstacles": lambda rng, s, e: base(rng, s, e) - 0.2}
    text = _csv(finals)
    # an extra episode held by the full method alone is left out of every pair
    text += "socialnav_map,0,99,0,0,0,0,0.9\n"
    rep = table2.report(text, ["socialnav_map/released", "socialnav_map"])
    assert list(rep) == ["socialnav_map"]  # the released rows are not in the CSV: skipped, not the end
    assert rep["socialnav_map"]["rows"]["full"]["method"] == "socialnav_map"
    assert rep["socialnav_map"]["rows"]["no_fusion"]["method"] == "socialnav_map/no_fusion"
    r = rep["socialnav_map"]
    assert r["episodes"] == 80 and r["seeds"] == [0, 1]
    v = {row: r["rows"][row]["verdict"] for row in table2.ROWS}
    assert v["no_intermediate_goal"] == "reproduces" and v["no_history"] == "contradicts"
    assert v["no_orientation"] == "unresolved" and v["no_dynamic_obstacles"] == "reproduces"
    # recomputed independently: the paired difference over the 80 common episodes
    e = np.arange(40)
    a = np.concatenate([0.5 + 0.01 * e - 0.01 * (e % 3)] * 2)
    b = np.concatenate([0.5 + 0.01 * e] * 2)
    d = stats.paired(np.array([float(f"{x:.6g}") for x in a]), np.array([float(f"{x:.6g}") for x in b]),
                     np.repeat([0, 1], 40))
    got = r["rows"]["no_fusion"]["paired"]["Final"]
    assert got["mean"] == pytest.approx(d["mean"]) and got["ci95"] == pytest.approx(d["ci95"])
    assert r["rows"]["full"]["summary"]["Final"]["mean"] == pytest.approx(float(np.mean(b)), abs=1e-6)
    md = table2.markdown(rep)
    line = [ln for ln in md.splitlines() if ln.startswith("| w/o Trajectory Fusion |")][0]
    assert f"{100 * d['mean']:+.2f} [{100 * d['ci95'][0]:+.2f}, {100 * d['ci95'][1]:+.2f}]" in line
    assert "| 57.73 |" in line and line.rstrip(" |").endswith(v["no_fusion"])
    tex = table2.latex(rep)
    assert tex.count(r"\\") >= 7 and "61.21" in tex


def test_ablation_command_writes_table2_from_the_csv(tmp_path, monkeypatch):
    """``snmap ablation`` rewrites table.md / table.tex as Table II and adds the report to
    results.json, computed from the episodes.csv the evaluation wrote (stubbed here)."""
    from types import SimpleNamespace

    from experiments import ablation
    from experiments.cli import build_parser
    from sncore.variants import ablation_of

    finals = {m: (lambda k: lambda rng, s, e: 0.5 + 0.01 * ((e * 7 + k) % 5))(k)
              for k, m in enumerate(ablation_of("socialnav_map"))}

    def fake_evaluate_run(run, **kw):
        assert run.labels == ablation_of("socialnav_map") and run.paired_with == "socialnav_map"
        (tmp_path / "episodes.csv").write_text(_csv(finals, n=10, seeds=(0,)))
        summ = {"mean": 0.5, "boot95": [0.4, 0.6]}
        return SimpleNamespace(doc={"episodes": 10, "seeds": [0], "preset": "socialnav_map",
                                    "methods": {m: {k: summ for k in COLS} for m in run.labels}})

    monkeypatch.setattr(ablation, "evaluate_run", fake_evaluate_run)
    args = build_parser().parse_args(["ablation", "--episodes", "10", "--out", str(tmp_path)])
    assert ablation.run(args) == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    assert set(doc["table2"]["socialnav_map"]["rows"]) == {"full", *table2.ROWS}
    assert (tmp_path / "table.md").read_text() == table2.markdown(table2.report((tmp_path / "episodes.csv").read_text(), ["socialnav_map"]))
    assert (tmp_path / "table2.png").stat().st_size > 1000 and "Trajectory Fusion" in (tmp_path / "table.tex").read_text()
    with pytest.raises(ValueError, match="--method must list full methods"):
        ablation.run(build_parser().parse_args(["ablation", "--method", "astar", "--out", str(tmp_path)]))


def test_ablation_of_socialnav_map_plus_runs_its_switches_and_keeps_evaluates_tables(tmp_path, monkeypatch):
    """``snmap ablation --method socialnav_map_plus``: the full method and one variant per addition
    switched off, paired with it; no Table II (its rows are not the paper's), evaluate's tables kept."""
    from types import SimpleNamespace

    from experiments import ablation
    from experiments.cli import build_parser
    from sncore.variants import ablation_of

    want = ["socialnav_map_plus", "socialnav_map_plus/no_safety", "socialnav_map_plus/no_velocity",
            "socialnav_map_plus/turn_lock", "socialnav_map_plus/no_turn_toward"]
    assert ablation_of("socialnav_map_plus") == want

    def fake_evaluate_run(run, **kw):
        assert run.labels == want and run.paired_with == "socialnav_map_plus"
        (tmp_path / "episodes.csv").write_text(_csv({m: (lambda rng, s, e: 0.5) for m in run.labels}, n=4, seeds=(0,)))
        (tmp_path / "table.md").write_text("evaluate's table")
        summ = {"mean": 0.5, "boot95": [0.4, 0.6]}
        return SimpleNamespace(doc={"episodes": 4, "seeds": [0], "preset": "socialnav_map",
                                    "methods": {m: {k: summ for k in COLS} for m in run.labels}})

    monkeypatch.setattr(ablation, "evaluate_run", fake_evaluate_run)
    args = build_parser().parse_args(["ablation", "--method", "socialnav_map_plus", "--episodes", "4",
                                      "--out", str(tmp_path)])
    assert ablation.run(args) == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    assert "table2" not in doc and set(doc["methods"]) == set(want)
    assert (tmp_path / "table.md").read_text() == "evaluate's table" and not (tmp_path / "table2.png").exists()
    assert (tmp_path / "ablation.png").stat().st_size > 1000


def test_rows_that_do_not_reproduce_get_their_mechanism_line():
    """A measured share of differing steps is attached to its row, and the markdown writes one
    line for each row whose verdict is not 'reproduces' (with its share), none for the others."""
    base = lambda rng, s, e: 0.5 + 0.01 * e  # noqa: E731
    finals = {"socialnav_map": base,
              "socialnav_map/no_intermediate_goal": lambda rng, s, e: base(rng, s, e) - 0.05,  # reproduces
              "socialnav_map/no_history": lambda rng, s, e: base(rng, s, e) + 0.05,  # contradicts
              "socialnav_map/no_orientation": lambda rng, s, e: base(rng, s, e) - 0.05,
              "socialnav_map/no_fusion": lambda rng, s, e: base(rng, s, e) - 0.05,
              "socialnav_map/no_dynamic_obstacles": lambda rng, s, e: base(rng, s, e) - 0.2}
    share = lambda p: {"pooled": p, "mean": p + 0.01, "ci95": [p, p + 0.02], "episodes": 64}  # noqa: E731
    mech = {"socialnav_map": {f"socialnav_map/{r}": share(0.01 * (i + 1)) for i, r in enumerate(table2.ROWS)}}
    rep = table2.report(_csv(finals), ["socialnav_map"], mech)
    rows = rep["socialnav_map"]["rows"]
    assert rows["no_history"]["acts_differently"]["pooled"] == 0.02 and "acts_differently" not in rows["full"]
    md = table2.markdown(rep)
    notes = [ln for ln in md.splitlines() if ln.startswith("- ")]
    assert len(notes) == 1 and notes[0].startswith("- w/o History Prediction (contradicts): humans are predicted")
    assert "otherwise at 2.0% of the steps (per-episode mean 3.0% [2.0, 4.0], 64 episodes)" in notes[0]
    assert table2._pct(-1e-18) == "0.0" and table2._pct(0.0123) == "1.2"  # no "-0.0" at an interval's edge
    assert not [ln for ln in table2.markdown(table2.report(_csv(finals), ["socialnav_map"])).splitlines()
                if ln.startswith("- ")]
