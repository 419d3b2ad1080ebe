"""How the method's per-grid loops batch under ``jax.vmap``: one grid after another or all at once.

The Eikonal solve and the disk stamping are loops whose trip counts differ per grid. On a CPU the
fast layout under ``vmap`` is one grid after another (``jax.custom_batching.sequential_vmap``: a
grid's working set stays in cache and each stops at its own count; about 6x faster, measured). On
a GPU that layout runs the grids one by one on a device built for thousands of them at once, so a
lockstep pool traces the method inside ``parallel_vmap()``, which makes the same functions batch
natively (every grid in each kernel, the loops run to the slowest grid's count). The values are
the same either way; the flag is read while a function is traced, never at run time.
"""

from __future__ import annotations

import contextlib
import threading

__all__ = ["is_parallel", "parallel_vmap", "per_grid"]

_state = threading.local()


@contextlib.contextmanager
def parallel_vmap(on: bool = True):
    """Inside this block, functions traced with ``per_grid`` loops batch natively under vmap."""
    prev = getattr(_state, "parallel", False)
    _state.parallel = bool(on)
    try:
        yield
    finally:
        _state.parallel = prev


def is_parallel() -> bool:
    return getattr(_state, "parallel", False)


def per_grid(fn, sequential):
    """``fn`` itself inside ``parallel_vmap()``, else ``sequential`` (``fn`` wrapped in
    ``sequential_vmap``): chosen while tracing."""
    return fn if is_parallel() else sequential
