"""The snmap command line: outputs, determinism and clear errors for bad flags."""

import json
import math

import numpy as np
import pytest

from experiments.cli import main


def test_bench_eikonal_writes_json(tmp_path, capsys):
    out = tmp_path / "b.json"
    assert main(["bench", "eikonal", "--sizes", "24,40", "--batch", "4", "--repeats", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["eikonal"]
    assert [r["size"] for r in rows] == [24, 40]
    for r in rows:
        # speed is the benchmark's to report, not a test's to assert: the ratio is of the two timings
        assert r["ratio"] == pytest.approx(r["jax_ms_per_grid"] / r["skfmm_ms_per_grid"], rel=1e-2)
        assert r["batch"] == 4
        assert r["max_abs_diff_vs_skfmm_order1"] <= 0.01
    assert "| grid |" in capsys.readouterr().out


@pytest.mark.parametrize("argv,field", [
    (["bench", "eikonal", "--sizes", "3"], "--sizes"),
    (["bench", "eikonal", "--batch", "0"], "--batch"),
    (["evaluate", "--methods", "nope"], "--methods"),
    (["evaluate", "--episodes", "0"], "--episodes"),
    (["evaluate", "--humans", "-1"], "--humans"),
    (["evaluate", "--scenario", "castle"], "--scenario"),
    (["evaluate", "--methods", "socialnav_map", "--set", "alpha=3"], "alpha must be in [0.0, 1.0]"),
    (["evaluate", "--methods", "astar", "--set", "alpha=0.5"], "--set alpha: no method in --methods (astar) takes it"),
    (["evaluate", "--methods", "socialnav_map/no_fusion", "--set", "fusion=true"],
     "fusion: socialnav_map/no_fusion sets it itself"),
    (["evaluate", "--methods", "no_such_package.policy:make"], "--methods no_such_package.policy:make: cannot import"),
    (["evaluate", "--run", "/nonexistent/run.json"], "--run /nonexistent/run.json"),
    (["evaluate", "--run", "/nonexistent/run.json", "--episodes", "3"], "--episodes cannot be given with it"),
    (["evaluate", "--observe", "noisy", "--humans-in-view"], "--humans-in-view is --observe fov"),
    (["evaluate", "--map", "/nonexistent.png"], "--map"),
    (["evaluate", "--preset", "habitat"], "--preset"),
    (["evaluate", "--methods", "astar", "--paired-with", "orca"], "--paired-with"),
    (["evaluate", "--pool", "gpu"], "--pool"),
    (["evaluate", "--humans-model", "rvo"], "--humans-model"),
    (["evaluate", "--observe", "xray"], "--observe"),
    (["evaluate", "--env", "obs_noise.detect_prob=1.5"], "obs_noise.detect_prob"),
    (["bench", "end_to_end", "--pool", "serial,vmap"], "--pool"),
])
def test_bad_flags_name_the_field(argv, field, capsys, tmp_path):
    argv = argv + (["--out", str(tmp_path)] if argv[0] == "evaluate" else [])
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert field in err and "error" in err


def test_evaluate_writes_results_and_is_deterministic(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    # fast_crowd, 2 slots per device, not recorded: the programs the paired and sweep tests and the
    # explore notebook's test compile (the saved episodes are the map-file test's)
    common = ["evaluate", "--methods", "astar", "--preset", "fast_crowd", "--episodes", "4", "--batch", "4",
              "--seed", "3"]
    assert main(common + ["--out", str(a)]) == 0
    assert main(common + ["--out", str(b)]) == 0
    ra, rb = json.loads((a / "results.json").read_text()), json.loads((b / "results.json").read_text())
    assert ra["methods"] == rb["methods"]  # same seed, same config: identical
    # each finished (method, seed) is a point; a rerun loads it instead of running it
    (point,) = (b / "points").glob("astar-seed3-*.npz")
    capsys.readouterr()
    assert main(common + ["--out", str(b)]) == 0
    assert "loaded from" in capsys.readouterr().out
    assert json.loads((b / "results.json").read_text())["methods"] == rb["methods"]
    z = dict(np.load(point))
    z["m_SR"] = np.zeros_like(z["m_SR"])
    np.savez(point, **z)
    assert main(common + ["--out", str(b)]) == 0
    assert json.loads((b / "results.json").read_text())["methods"]["astar"]["SR"]["mean"] == 0.0
    # a point that does not load (truncated by a kill) is named and recomputed, never read
    point.write_bytes(point.read_bytes()[:200])
    capsys.readouterr()
    assert main(common + ["--out", str(b)]) == 0
    cap = capsys.readouterr()
    assert f"{point} does not load" in cap.err and "loaded from" not in cap.out
    assert json.loads((b / "results.json").read_text())["methods"] == rb["methods"]
    # a second command writing into the same folder is refused in one line
    import fcntl

    with open(b / ".snmap.lock", "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.truncate(0)
        held.write("pid 12345\n")
        held.flush()
        assert main(common + ["--out", str(b)]) == 2
        assert "is being written by another snmap command (pid 12345)" in capsys.readouterr().err
    # the run file written with the folder runs the same run again (here into a new folder: the
    # same numbers, computed afresh)
    capsys.readouterr()
    assert main(["evaluate", "--run", str(b / "run.json"), "--out", str(tmp_path / "c")]) == 0
    assert "loaded from" not in capsys.readouterr().out
    assert (tmp_path / "c" / "episodes.csv").read_text() == (a / "episodes.csv").read_text()
    doc = json.loads((tmp_path / "c" / "results.json").read_text())
    assert doc["run"]["out"] == str(tmp_path / "c") and doc["code"]["numerics"]["envs"] >= 1
    assert doc["code"]["backend"] == "cpu" and doc["settings"]["astar"] == {"method": "astar"}
    m = ra["methods"]["astar"]
    import csv

    rows = list(csv.DictReader((a / "episodes.csv").read_text().splitlines()))
    for k in ["SR", "SPL", "PSC", "H_Coll", "Final"]:  # the summary recomputes from the per-episode CSV
        x = np.array([float(r[k]) for r in rows])
        half = 1.96 * x.std(ddof=1) / 2.0
        assert m[k]["mean"] == pytest.approx(x.mean(), abs=1e-5)
        assert m[k]["ci95"] == pytest.approx([x.mean() - half, x.mean() + half], abs=1e-5)
    assert m["SPL"]["mean"] <= m["SR"]["mean"] + 1e-9
    assert ra["episodes"] == 4 and ra["seeds"] == [3]
    assert not (a / "episodes-astar.npz").exists()  # trajectories only with --save-episodes


def test_importing_prints_nothing():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import envs.env, envs.baselines, experiments.cli, experiments.evaluate"],
                       capture_output=True, text=True, check=True)
    assert r.stdout == "" and r.stderr == ""


def test_paired_difference_and_episode_csv(tmp_path):
    out = tmp_path / "p"
    # astar and socialnav_map on fast_crowd, 2 slots per device: the evaluate and sweep tests' programs
    argv = ["evaluate", "--preset", "fast_crowd", "--methods", "astar,socialnav_map",
            "--episodes", "3", "--batch", "4", "--seed", "1", "--paired-with", "astar", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["preset"] == "fast_crowd" and doc["scenario"]["config"]["robot"]["forward_m"] == 0.25
    import csv

    rows = list(csv.DictReader((out / "episodes.csv").read_text().splitlines()))
    assert len(rows) == 2 * 3 and {r["seed"] for r in rows} == {"1"}
    per = {}
    for r in rows:
        per.setdefault(r["method"], []).append(float(r["Final"]))
    d = doc["methods"]["socialnav_map"]["paired_vs"]["astar"]["Final"]
    want = np.mean(np.array(per["socialnav_map"]) - np.array(per["astar"]))
    assert d["mean"] == pytest.approx(want, abs=1e-5)
    diff = np.array(per["socialnav_map"]) - np.array(per["astar"])
    se = diff.std(ddof=1) / np.sqrt(len(diff))  # from the CSV (6 digits): the paired interval and test
    assert d["ci95"] == pytest.approx([want - 1.96 * se, want + 1.96 * se], abs=1e-5)
    if se > 0:
        assert d["p"] == pytest.approx(math.erfc(abs(want / se) / math.sqrt(2)), abs=1e-3)


def test_sweep_writes_points_resumes_and_is_a_results_folder(tmp_path, capsys):
    from experiments import sweep
    from experiments.points import read_point

    out = tmp_path / "sw"
    argv = ["sweep", "--r-human", "0.25", "--alpha", "0.5,1.0", "--episodes", "3", "--batch", "4",
            "--preset", "fast_crowd", "--seed", "2", "--out", str(out)]
    assert main(argv) == 0
    rows = (out / "sweep.csv").read_text().strip().splitlines()
    assert rows[0].startswith("r_human,alpha,SR,SR_lo,SR_hi") and len(rows) == 3
    # a point per grid point and seed, each recording the settings it ran with
    by_alpha = {read_point(f)[2]["method"]["settings"]["alpha"]: f for f in (out / "points").glob("socialnav_map-seed2-*.npz")}
    assert set(by_alpha) == {0.5, 1.0}
    assert {read_point(f)[2]["method"]["settings"]["r_human"] for f in by_alpha.values()} == {0.25}
    kept, lost = by_alpha[0.5], by_alpha[1.0]
    stamp = kept.stat().st_mtime_ns
    final_before = [line.split(",")[14] for line in rows[1:]]
    lost.unlink()  # as if the sweep was killed while this point was in flight
    capsys.readouterr()
    assert main(argv) == 0
    assert "1 of 2 points already" in capsys.readouterr().out
    assert kept.stat().st_mtime_ns == stamp and lost.exists()  # only the missing point ran again
    rows2 = (out / "sweep.csv").read_text().strip().splitlines()
    assert [line.split(",")[14] for line in rows2[1:]] == final_before  # same episodes, same numbers
    # killed between writing a point and renaming it: the .tmp.npz is never read as a point; a
    # point file that does not load (truncated) is named and recomputed
    data = lost.read_bytes()
    lost.unlink()
    lost.with_name(lost.stem + ".tmp.npz").write_bytes(data)
    kept.write_bytes(kept.read_bytes()[:100])
    capsys.readouterr()
    assert main(argv) == 0
    cap = capsys.readouterr()
    assert "0 of 2 points already" in cap.out and f"{kept} does not load" in cap.err
    rows3 = (out / "sweep.csv").read_text().strip().splitlines()
    assert rows3 == rows2
    best = json.loads((out / "best.json").read_text())
    assert best["paper_point"] == [0.25, 0.5] and (out / "final_heatmap.png").exists()
    # a results folder like any other: its points read back per grid point, the run file reruns it
    pts = sweep.read_points(out)
    assert set(pts) == {(0.25, 0.5), (0.25, 1.0)} and all(len(v["Final"]) == 3 for v in pts.values())
    final = {float(r.split(",")[1]): float(r.split(",")[14]) for r in rows3[1:]}
    for p, v in pts.items():
        assert float(np.mean(v["Final"])) == pytest.approx(final[p[1]], rel=1e-5)
    assert main(["evaluate", "--run", str(out / "run.json"), "--out", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again" / "episodes.csv").read_text() == (out / "episodes.csv").read_text()


def test_render_writes_an_animated_gif_with_a_metrics_frame(tmp_path, capsys):
    from PIL import Image

    out = tmp_path / "ep.gif"
    assert main(["render", "--method", "socialnav_map", "--preset", "fast_crowd", "--seed", "0", "--episode", "1",
                 "--every", "8", "--out", str(out)]) == 0
    msg = capsys.readouterr().out
    steps = int(msg.split(" steps")[0].split()[-1])
    im = Image.open(out)
    assert im.n_frames == len(range(0, steps, 8)) + 2  # every 8th step, the last one, the metrics frame
    im.seek(im.n_frames - 2)
    last = np.asarray(im.convert("RGB"), np.int32)
    im.seek(im.n_frames - 1)
    final = np.asarray(im.convert("RGB"), np.int32)
    assert np.abs(final - last).sum() > 0  # the metrics line is drawn on the final frame
    assert main(["render", "--out", str(tmp_path / "x.png")]) == 2


def test_set_values_reach_the_policy(tmp_path):
    import csv

    # fast_crowd, 2 slots per device, not recorded: the paired test's socialnav_map program (the
    # hyperparameters are traced, so --set needs no program of its own)
    common = ["evaluate", "--methods", "socialnav_map", "--preset", "fast_crowd", "--episodes", "3",
              "--batch", "4", "--seed", "5"]
    assert main(common + ["--out", str(tmp_path / "a")]) == 0
    assert main(common + ["--out", str(tmp_path / "b"), "--set", "r_human=0.5", "--set", "pred_width=0.5"]) == 0
    ra = json.loads((tmp_path / "a" / "results.json").read_text())
    rb = json.loads((tmp_path / "b" / "results.json").read_text())
    assert ra["settings"]["socialnav_map"]["hyper"]["r_human"] == 0.25
    assert rb["settings"]["socialnav_map"]["hyper"]["r_human"] == 0.5
    ea, eb = (list(csv.DictReader((tmp_path / d / "episodes.csv").read_text().splitlines())) for d in "ab")
    assert [r["episode"] for r in ea] == [r["episode"] for r in eb]  # the same episodes
    # bigger human disks change what the robot does: some episode ends elsewhere, later or nearer someone
    assert any((x["path_m"], x["steps"], x["min_human_m"]) != (y["path_m"], y["steps"], y["min_human_m"])
               for x, y in zip(ea, eb))


def test_map_file_and_buildings_scenario_through_the_cli(tmp_path):
    import csv

    from PIL import Image

    occ = np.zeros((100, 100), bool)
    occ[:2] = occ[-2:] = occ[:, :2] = occ[:, -2:] = True
    occ[20:80, 50] = True  # a wall in the middle
    Image.fromarray(np.where(occ, 0, 255).astype(np.uint8)).save(tmp_path / "m.png")
    out = tmp_path / "map"
    assert main(["evaluate", "--methods", "astar", "--episodes", "3", "--batch", "2", "--map", str(tmp_path / "m.png"),
                 "--map-resolution", "0.05", "--humans", "1", "--out", str(out), "--save-episodes"]) == 0
    ep = np.load(out / "episodes-astar.npz")
    T = 500  # the default max_steps: T + 1 poses (the start first), T actions
    assert ep["robot"].shape == (3, T + 1, 3) and ep["humans"].shape[:2] == (3, T + 1)
    assert ep["actions"].shape == (3, T) and ep["occupancy"].dtype == bool
    np.testing.assert_allclose(ep["robot"][:, 0], ep["start"], atol=1e-6)  # it starts at the start pose
    for e in range(3):  # the episodes ran on the given plan
        np.testing.assert_array_equal(ep["occupancy"][e], occ)
    # the saved trajectories' lengths equal the path_m metric of the per-episode CSV
    rows = [r for r in csv.DictReader(open(out / "episodes.csv")) if r["method"] == "astar"]
    steps = ep["actions"].shape[1]
    for e, r in enumerate(rows):
        n = int(float(r["steps"]))
        assert 0 < n <= steps
        walked = np.linalg.norm(np.diff(ep["robot"][e, : n + 1, :2], axis=0), axis=1).sum()
        assert abs(walked - float(r["path_m"])) < 1e-3
    b = tmp_path / "b"
    assert main(["evaluate", "--methods", "astar", "--episodes", "2", "--scenario", "buildings",
                 "--out", str(b), "--save-episodes"]) == 0
    r = json.loads((b / "results.json").read_text())
    assert r["scenario"]["name"] == "buildings" and r["scenario"]["config"]["scene"]["size_m"] == 16.0
    # the episodes ran on the buildings plans of their keys (rebuilt here from the key), not apartments
    import jax

    from envs.config import scenario_config
    from envs.floorplan import generate
    from experiments.points import episode_keys

    ep = np.load(b / "episodes-astar.npz")
    rows = list(csv.DictReader(open(b / "episodes.csv")))
    scene = scenario_config("buildings")
    for e, key in enumerate(episode_keys(0, 2)):
        assert rows[e]["redraws"] == "0"
        plan = np.asarray(generate(jax.random.split(key, 4)[0], scene)) > 0
        assert plan.shape == (320, 320)
        np.testing.assert_array_equal(ep["occupancy"][e], plan)
        assert 3.0 <= float(ep["geodesic_m"][e]) <= 14.0


def test_min_human_distance_is_summarised_over_episodes_with_humans_only():
    import math

    from experiments.results import summarise_metric

    x = np.array([1.0, np.inf, 3.0, np.inf])
    seeds = np.array([0, 0, 1, 1])
    s = summarise_metric("min_human_m", x, seeds)
    assert s["mean"] == 2.0 and s["episodes"] == 2 and s["seed_means"] == [1.0, 3.0]
    assert s["ci95"] == pytest.approx([2.0 - 1.96 * math.sqrt(2) / math.sqrt(2), 2.0 + 1.96])  # sd of (1, 3)
    assert s["boot95"] == [2.0, 2.0]  # one finite episode per seed, resampled within its seed: no spread
    assert summarise_metric("min_human_m", np.full(3, np.inf), np.zeros(3)) == {"mean": None, "episodes": 0}
    # no NaN/Infinity in JSON
    json.dumps(s, allow_nan=False)


@pytest.mark.parametrize("model,avoidance", [(None, "repel"), ("walkers", "repel"), ("social_force", "social_force"),
                                             ("sfm", "social_force"), ("orca", "orca")])
def test_humans_model_flag_sets_the_environments_human_model(model, avoidance):
    """`--humans-model` (the issue's `sfm|orca` spellings included) reaches `humans.avoidance`;
    without it, or with `walkers`, the preset's own walkers stay (the default preset's: repel)."""
    from experiments.cli import build_parser
    from experiments.flags import build_env

    argv = ["evaluate", "--methods", "astar", "--out", "/nonexistent"]
    args = build_parser().parse_args(argv + ([] if model is None else ["--humans-model", model]))
    assert build_env(args).cfg.humans.avoidance == avoidance
