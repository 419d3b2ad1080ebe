"""Every file the commands write, written atomically, and the lock on an output folder.

A killed run leaves the old file or the new one, never half of one: each writer writes a sibling
``NAME.tmp`` (``STEM.tmp.npz`` for arrays, so that NumPy keeps the name) and renames it over the
target. In a run of several processes only process 0 writes (``experiments.hosts.is_main``).
"""

from __future__ import annotations

import io
import json
import os
import pathlib

from experiments.hosts import is_main

__all__ = ["OutLock", "tmp_name", "write_bytes", "write_figure", "write_json", "write_npz", "write_text", "write_with"]


def tmp_name(path) -> pathlib.Path:
    """The temporary sibling a write goes through: ``a.npz`` -> ``a.tmp.npz``, ``a.json`` ->
    ``a.json.tmp``. Readers of a folder skip these names (a kill may leave one behind)."""
    path = pathlib.Path(path)
    if path.suffix == ".npz":
        return path.with_name(path.stem + ".tmp.npz")
    return path.with_name(path.name + ".tmp")


def write_bytes(path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (process 0 only); creates the parent folder."""
    if not is_main():
        return
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(path)
    tmp.write_bytes(data)
    os.replace(tmp, path)


def write_with(path, writer) -> None:
    """Atomically write ``path`` with ``writer(tmp_path)``, a program that writes a file itself
    (ffmpeg); process 0 only."""
    if not is_main():
        return
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_name(path)
    writer(tmp)
    os.replace(tmp, path)


def write_text(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (process 0 only)."""
    write_bytes(path, text.encode())


def write_json(path, doc, indent: int = 2) -> None:
    """Write ``doc`` as JSON atomically (process 0 only); NaN and infinity are refused, so a
    results file never holds a value that standard JSON readers reject."""
    write_text(path, json.dumps(doc, indent=indent, allow_nan=False) + "\n")


def write_npz(path, compressed: bool = False, **arrays) -> None:
    """Write ``arrays`` as an .npz (no pickle) atomically (process 0 only)."""
    import numpy as np

    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    write_bytes(path, buf.getvalue())


def write_figure(fig, path, **savefig_kw) -> None:
    """Save a matplotlib figure (format from the suffix: .png, .pdf, .gif...) atomically."""
    path = pathlib.Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", **savefig_kw)
    write_bytes(path, buf.getvalue())


class OutLock:
    """An exclusive lock on an output folder while a command runs (process 0 only in a run of
    several): a second snmap command writing into the same folder is refused in one line, instead
    of both interleaving their files. ``snmap`` releases it when the command ends; the OS when the
    process does (a killed run leaves no stale lock)."""

    _held: dict = {}

    @classmethod
    def take(cls, folder):
        import fcntl

        folder = pathlib.Path(folder).resolve()
        if not is_main() or folder in cls._held:
            return
        folder.mkdir(parents=True, exist_ok=True)
        f = open(folder / ".snmap.lock", "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            who = (f.read().strip().splitlines() or ["another process"])[-1]
            f.close()
            raise ValueError(f"{folder} is being written by another snmap command ({who}); "
                             "wait for it or use another --out") from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()}\n")
        f.flush()
        cls._held[folder] = f

    @classmethod
    def release_all(cls):
        """Release every folder this process holds (at the end of a command)."""
        for f in cls._held.values():
            f.close()
        cls._held.clear()
