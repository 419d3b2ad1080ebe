"""Draw the hand-made floor plans of this folder (PNG, 5 cm a pixel, black = wall).

Run from the repository root: ``.venv/bin/python envs/data/plans/draw.py``. The plans are
simple on purpose: each stresses one thing the procedural scenarios do not.

- ``corridors.png`` (20 x 20 m): one long corridor 1.2 m wide (a narrow office corridor) folded
  five times, its turns 180 degrees, with a 1.0 m pinch (a door frame) on every leg.
- ``offices.png`` (24 x 14 m): a 2 m corridor with eight 4 x 5 m offices on each side, each
  entered by a 0.9 m door and holding a 1.6 x 0.8 m desk; two pairs of offices are joined by an
  inner door.
- ``l_hall.png`` (20 x 20 m): an L-shaped hall, arms 5 m wide, with 0.4 m square pillars every
  3 m along the arms' centre lines.
"""

from __future__ import annotations

import pathlib

import numpy as np

RES = 0.05  # m per pixel


def _cells(m: float) -> int:
    return int(round(m / RES))


def _box(occ, x0, y0, x1, y1, value):
    """Set the cells of the axis-aligned box [x0, x1) x [y0, y1) (metres; x = column, y = row)."""
    occ[_cells(y0):_cells(y1), _cells(x0):_cells(x1)] = value


def corridors() -> np.ndarray:
    occ = np.ones((_cells(20), _cells(20)), bool)
    w = 1.2
    ys = [1.0 + i * 3.6 for i in range(5)]  # the legs' lower edges: 1.0, 4.6, ..., 15.4 m
    for i, y in enumerate(ys):
        _box(occ, 1.0, y, 19.0, y + w, False)  # a leg, 18 m long
        if i + 1 < len(ys):  # the turn to the next leg, at alternate ends
            x = 17.8 if i % 2 == 0 else 1.0
            _box(occ, x, y, x + w, ys[i + 1] + w, False)
        px = 6.0 if i % 2 == 0 else 13.0  # a door frame: 0.1 m jambs on both sides
        _box(occ, px, y, px + 0.2, y + 0.1, True)
        _box(occ, px, y + w - 0.1, px + 0.2, y + w, True)
    return occ


def offices() -> np.ndarray:
    occ = np.ones((_cells(14), _cells(24)), bool)
    cy0, cy1 = 6.0, 8.0  # the corridor
    _box(occ, 0.5, cy0, 23.5, cy1, False)
    for i in range(8):
        x0 = 0.5 + i * (23.0 / 8)
        x1 = x0 + 23.0 / 8 - 0.1  # 0.1 m partition walls
        for lo, hi, door_y in ((1.0, cy0 - 0.1, cy0 - 0.1), (cy1 + 0.1, 13.0, cy1)):
            _box(occ, x0, lo, x1, hi, False)  # the office
            dx = x0 + 0.4
            _box(occ, dx, door_y, dx + 0.9, door_y + 0.1, False)  # its door to the corridor
            mid = (lo + hi) / 2
            _box(occ, x0 + 0.6, mid - 0.4, x0 + 2.2, mid + 0.4, True)  # the desk
    for i in (2, 5):  # inner doors between neighbouring offices on both sides
        x = 0.5 + (i + 1) * (23.0 / 8) - 0.1
        for y in (2.5, 10.5):
            _box(occ, x, y, x + 0.1, y + 0.9, False)
    return occ


def l_hall() -> np.ndarray:
    occ = np.ones((_cells(20), _cells(20)), bool)
    _box(occ, 1.0, 1.0, 19.0, 6.0, False)  # the horizontal arm
    _box(occ, 1.0, 1.0, 6.0, 19.0, False)  # the vertical arm
    for k in range(1, 6):
        c = 1.0 + 3.0 * k
        _box(occ, c - 0.2, 3.3, c + 0.2, 3.7, True)  # pillars along the horizontal arm
        _box(occ, 3.3, c - 0.2, 3.7, c + 0.2, True)  # and the vertical one
    return occ


PLANS = {"corridors": corridors, "offices": offices, "l_hall": l_hall}


def main():
    from PIL import Image

    here = pathlib.Path(__file__).parent
    for name, draw in PLANS.items():
        occ = draw()
        Image.fromarray(np.where(occ, 0, 255).astype(np.uint8)).save(here / f"{name}.png")
        print(f"{name}.png: {occ.shape[1] * RES:g} x {occ.shape[0] * RES:g} m, {100 * (~occ).mean():.1f}% free")


if __name__ == "__main__":
    main()
