"""The hand-drawn plans (envs/data/plans): the shipped PNGs are what draw.py draws, they load
through the map-file reader, and each one's free space is one connected region (so any start can
reach any goal and no episode is drawn in a sealed room)."""

import importlib.util
import pathlib

import numpy as np
import pytest

from envs.floorplan import load_map_file

DIR = pathlib.Path(__file__).resolve().parents[1] / "envs" / "data" / "plans"


def _draw():
    spec = importlib.util.spec_from_file_location("draw_plans", DIR / "draw.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _components(free: np.ndarray) -> int:
    """The number of 4-connected regions of ``free`` (a plain flood fill, independent of the
    project's solvers)."""
    seen = np.zeros_like(free)
    count = 0
    for start in zip(*np.nonzero(free)):
        if seen[start]:
            continue
        count += 1
        stack = [start]
        seen[start] = True
        while stack:
            i, j = stack.pop()
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= a < free.shape[0] and 0 <= b < free.shape[1] and free[a, b] and not seen[a, b]:
                    seen[a, b] = True
                    stack.append((a, b))
    return count


@pytest.mark.parametrize("name", ["corridors", "offices", "l_hall"])
def test_plan_files_are_the_drawn_plans_and_connected(name):
    drawn = _draw().PLANS[name]()
    assert _components(~drawn) == 1
    heights = load_map_file(DIR / f"{name}.png", 0.05)
    occ = heights > 0
    inner = drawn.copy()
    inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = True  # the reader closes the border
    np.testing.assert_array_equal(occ, inner)
    assert (~occ).mean() > 0.2  # a plan, not a wall


def test_the_corridor_is_1_2_m_wide_with_1_0_m_door_frames():
    occ = _draw().corridors()
    col = occ[:, int(3.0 / 0.05)]  # a cut across the legs at x = 3 m, away from turns and frames
    runs = np.diff(np.flatnonzero(np.diff(np.r_[True, col, True].astype(int)) != 0))[::2]
    assert list(runs) == [24] * 5  # five legs, 24 cells = 1.2 m each
    frame = occ[:, int(6.05 / 0.05)]  # through the first leg's door frame
    assert (~frame[int(1.0 / 0.05):int(2.2 / 0.05)]).sum() == 20  # 1.0 m open
