"""The simulator's committed reference episodes (each preset, scenario kind, human model and
observation tier, with A* or ORCA) recompute under today's code and numerics versions
(tests/numerics.py)."""

import pytest

from tests.numerics import FOLDERS, check


def test_every_reference_folder_is_checked():
    assert {"methods", "falcon", "fast_crowd", "replay", "plan", "orca_crowds", "noisy"} <= set(FOLDERS)


@pytest.mark.slow
@pytest.mark.parametrize("name", [f for f in FOLDERS if f != "methods"])
def test_the_simulator_recomputes_its_reference_episodes(name, monkeypatch):
    check(name, monkeypatch)
