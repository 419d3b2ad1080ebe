"""No committed point claims today's code while differing from it: the README's main job's
points (docs/results/quickstart), stamped current, recompute (16 episodes each)."""

import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_committed_points_stamped_current_recompute(monkeypatch):
    from experiments.verify import verify_folder
    from tests.numerics import RTOL

    monkeypatch.chdir(ROOT)
    rows = verify_folder(ROOT / "docs" / "results" / "quickstart", episodes=16, rtol=RTOL)
    assert len(rows) == 2 and all(r["status"] != "unknown" for r in rows), rows
    wrong = [r for r in rows if r["stamp_current"] and r["status"] != "current"]
    assert not wrong, wrong
