"""ETH/UCY pedestrian tracks: reading the files and cutting the standard prediction windows.

Files are tab-separated ``frame_id ped_id x y`` (metres, world plane), frame ids stepping by 10 =
0.4 s (2.5 Hz); the bundled test splits are in ``envs/data/ethucy`` (README there, with the
citations). NumPy only: this runs once per file, outside any compiled loop.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np

__all__ = ["DATA_DIR", "FRAME_S", "Tracks", "read_tracks", "scene_files", "windows"]

DATA_DIR = os.path.join(os.path.dirname(__file__), "data", "ethucy")
FRAME_S = 0.4  # seconds between consecutive frames of the shared files


@dataclasses.dataclass(frozen=True)
class Tracks:
    """One scene's rows, sorted by frame then pedestrian: ``frame`` int[R], ``ped`` int[R],
    ``xy`` float[R, 2] (m)."""

    name: str
    frame: np.ndarray
    ped: np.ndarray
    xy: np.ndarray


def read_tracks(path: str, name: str | None = None) -> Tracks:
    """Read one track file; a malformed file is refused with the file and line named."""
    rows = []
    with open(path) as f:
        for i, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 4:
                raise ValueError(f"{path}:{i}: expected 4 columns 'frame_id ped_id x y'; got {len(parts)}")
            try:
                vals = [float(p) for p in parts]
            except ValueError:
                raise ValueError(f"{path}:{i}: non-numeric value in {line.strip()!r}") from None
            if not all(np.isfinite(vals)):
                raise ValueError(f"{path}:{i}: non-finite value in {line.strip()!r}")
            rows.append(vals)
    if not rows:
        raise ValueError(f"{path}: no rows")
    a = np.asarray(rows, np.float64)
    order = np.lexsort((a[:, 1], a[:, 0]))
    a = a[order]
    name = name or os.path.splitext(os.path.basename(path))[0]
    return Tracks(name=name, frame=a[:, 0].astype(np.int64), ped=a[:, 1].astype(np.int64), xy=a[:, 2:4])


def scene_files(data_dir: str) -> list[tuple[str, str]]:
    """(scene name, file path) for every ``*.txt`` under ``data_dir`` (the scene is the folder
    name when the file sits in a sub-folder), sorted."""
    if not os.path.isdir(data_dir):
        raise ValueError(f"--data must be a directory of track files; got {data_dir!r}")
    out = []
    for root, _, files in os.walk(data_dir):
        for fn in files:
            if fn.endswith(".txt"):
                rel = os.path.relpath(root, data_dir)
                name = os.path.splitext(fn)[0] if rel == "." else rel.replace(os.sep, "/")
                out.append((name, os.path.join(root, fn)))
    if not out:
        raise ValueError(f"--data: no *.txt track files under {data_dir!r}")
    return sorted(out)


def windows(tr: Tracks, obs: int = 8, pred: int = 12, min_peds: int = 2):
    """The standard (Social GAN) windows: ``obs + pred`` consecutive frames of the file, sliding by
    one frame; a pedestrian counts in a window when present in all of them, and a window is kept
    when at least ``min_peds`` pedestrians count. Returns ``xy`` [P, obs + pred, 2] (one row per
    pedestrian-window, metres) and ``window`` int[P] (the window each row belongs to)."""
    L = obs + pred
    frames = np.unique(tr.frame)
    if len(frames) < L:
        return np.zeros((0, L, 2)), np.zeros((0,), np.int64)
    fidx = np.searchsorted(frames, tr.frame)  # frame index of each row
    peds = np.unique(tr.ped)
    pidx = np.searchsorted(peds, tr.ped)
    # dense [frames, peds] position table with a presence mask
    pos = np.zeros((len(frames), len(peds), 2))
    present = np.zeros((len(frames), len(peds)), bool)
    pos[fidx, pidx] = tr.xy
    present[fidx, pidx] = True
    # a pedestrian is in window s when present in frames s .. s + L - 1 (running count)
    c = np.concatenate([np.zeros((1, len(peds)), np.int64), np.cumsum(present, 0)], 0)
    full = (c[L:] - c[:-L]) == L  # [S, peds]
    keep = full.sum(1) >= min_peds
    s_idx, p_idx = np.nonzero(full & keep[:, None])
    steps = s_idx[:, None] + np.arange(L)[None]
    return pos[steps, p_idx[:, None]], s_idx
