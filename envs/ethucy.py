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
FRAME_STEP = 10  # frame-id difference of consecutive frames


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


def scenes(data_dir: str) -> list[tuple[str, list[str]]]:
    """(scene name, its track files) under ``data_dir``: a sub-folder is one scene, however many
    files it splits its recording into (the protocol pools a scene's windows); a file directly in
    ``data_dir`` is a scene of its own. Sorted by name."""
    out: dict[str, list[str]] = {}
    for name, path in scene_files(data_dir):
        out.setdefault(name, []).append(path)
    return sorted(out.items())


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


# ----------------------------------------------------------------------------- replayed crowds
NOMINAL_WALK_MPS = 1.3  # preferred walking speed (m/s): a simulator step is human step_m / this


def sim_step_s(human_step_m: float) -> float:
    """Seconds one simulator step stands for: the time a human walking at 1.3 m/s takes for the
    preset's human step (0.0833 m: 0.064 s)."""
    return human_step_m / NOMINAL_WALK_MPS


@dataclasses.dataclass(frozen=True)
class Replay:
    """One scene's tracks as a dense table on the frame grid, shifted into a square open area.

    xy float32[F, P, 2] (m, scene frame: the area's corner at 0), present bool[F, P], size_m: the
    area's edge (tracks' bounding box plus ``margin_m`` on each side)."""

    name: str
    xy: np.ndarray
    present: np.ndarray
    size_m: float


def load_replay(path: str, margin_m: float = 1.0) -> Replay:
    """A track file, or a folder holding exactly one, as a ``Replay``."""
    if os.path.isdir(path):
        files = scene_files(path)
        if len(files) != 1:
            raise ValueError(f"--scenario ethucy:DIR: DIR must hold exactly one track file; {path!r} holds {len(files)}")
        name, path = files[0]
    elif os.path.isfile(path):
        name = os.path.splitext(os.path.basename(path))[0]
    else:
        raise ValueError(f"--scenario ethucy:DIR: no such file or folder {path!r}")
    tr = read_tracks(path, name)
    # on the frame-id grid (ids step by FRAME_STEP = 0.4 s): a gap in the ids is a gap in time
    steps = np.diff(np.unique(tr.frame))
    if len(steps) and np.any(steps % FRAME_STEP):
        raise ValueError(f"{path}: frame ids must step by multiples of {FRAME_STEP}")
    fi = (tr.frame - tr.frame.min()) // FRAME_STEP
    peds = np.unique(tr.ped)
    pi = np.searchsorted(peds, tr.ped)
    frames = np.arange(fi.max() + 1)
    lo = tr.xy.min(0) - margin_m
    size = float((tr.xy.max(0) - lo + margin_m).max())
    xy = np.zeros((len(frames), len(peds), 2), np.float32)
    present = np.zeros((len(frames), len(peds)), bool)
    xy[fi, pi] = tr.xy - lo
    present[fi, pi] = True
    return Replay(name=name, xy=xy, present=present, size_m=size)


def open_area(size_m: float, res: float, wall_height_m: float = 2.5) -> np.ndarray:
    """float32[n, n] heights: an empty square with its boundary as walls (two cells thick)."""
    n = int(np.ceil(size_m / res))
    h = np.zeros((n, n), np.float32)
    h[:2] = h[-2:] = h[:, :2] = h[:, -2:] = wall_height_m
    return h
