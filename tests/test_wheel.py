"""The package as a user installs it: a wheel built from the repository, installed (not editable)
into a fresh virtual environment, runs every registered method outside the repository."""

import json
import pathlib
import subprocess
import sys
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_a_wheel_installed_in_a_fresh_environment_runs_every_registered_method(tmp_path):
    from experiments.methods import METHODS

    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(ROOT)], check=True,
                   cwd=tmp_path, capture_output=True, timeout=600)
    (wheel,) = dist.glob("snmap-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for f in ("envs/baselines/astar.py", "envs/baselines/ppo.py", "envs/rvo.py", "sncore/variants.py",
              "experiments/run.py", "envs/data/ppo/ppo/params.npz", "envs/data/ethucy/zara1/crowds_zara01.txt",
              "envs/data/plans/offices.png"):
        assert f in names, f
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py, snmap = venv / "bin" / "python", venv / "bin" / "snmap"
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(wheel)], check=True, timeout=1800, capture_output=True)
    run = tmp_path / "elsewhere"  # outside the repository: only the installed package can be imported
    run.mkdir()
    where = subprocess.run([str(py), "-c", "import envs.baselines, sncore, experiments; print(envs.baselines.__file__)"],
                           cwd=run, check=True, capture_output=True, text=True).stdout
    assert str(venv) in where and str(ROOT) not in where
    methods = sorted(METHODS)
    r = subprocess.run([str(snmap), "evaluate", "--methods", ",".join(methods), "--episodes", "2", "--batch", "2",
                        "--env", "max_steps=40", "--out", str(run / "out")], cwd=run, capture_output=True, text=True,
                       timeout=3000)
    assert r.returncode == 0, r.stderr[-3000:]
    doc = json.loads((run / "out" / "results.json").read_text())
    assert sorted(doc["methods"]) == methods
    assert doc["code"]["commit"] is None and doc["code"]["snmap"] == "0.1.0"  # not a checkout: no commit to name
    assert all(doc["methods"][m]["steps"]["mean"] >= 1 for m in methods)
