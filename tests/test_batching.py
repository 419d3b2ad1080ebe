"""sncore.batching: which layout a traced per-grid loop takes (read while tracing, per thread)."""

import threading

from sncore.batching import is_parallel, parallel_vmap, per_grid


def test_grid_by_grid_is_the_default_in_every_thread_and_the_block_restores_what_was_there():
    seen = []
    t = threading.Thread(target=lambda: seen.append(is_parallel()))
    t.start()
    t.join()
    assert seen == [False]  # a thread that never entered the block traces grid by grid
    with parallel_vmap():
        assert is_parallel() is True
        with parallel_vmap(False):  # nested: off inside, back on after
            assert is_parallel() is False
        assert is_parallel() is True
        # the flag is per thread: another thread is not switched
        t = threading.Thread(target=lambda: seen.append(is_parallel()))
        t.start()
        t.join()
        assert seen == [False, False]
    assert is_parallel() is False
    try:  # restored on the way out of an exception too
        with parallel_vmap():
            raise KeyError
    except KeyError:
        pass
    assert is_parallel() is False


def test_per_grid_picks_the_function_for_the_layout():
    def fn():
        pass

    def seq():
        pass

    assert per_grid(fn, seq) is seq
    with parallel_vmap():
        assert per_grid(fn, seq) is fn
