import os

import pytest

# Loading a cached program makes XLA:CPU log harmless lines at ERROR level (as snmap does, hide them).
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")

# Two XLA host devices, as snmap uses, so that the sharded paths are tested.
# Must be set before jax is imported anywhere.
_flag = "--xla_force_host_platform_device_count"
if _flag not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_flag}=2").strip()


def pytest_configure(config):
    """One persistent compilation cache for the whole run: tests that build the same programs
    (the same env layouts and slot counts in different modules) load them instead of compiling
    again. A fresh folder per run (an empty cache, as a fresh machine has), unless SNMAP_TEST_CACHE
    names one; SNMAP_TEST_NOCACHE=1 turns it off (to measure what it saves)."""
    import tempfile

    import jax

    if os.environ.get("SNMAP_TEST_NOCACHE"):
        return

    path = os.environ.get("SNMAP_TEST_CACHE")
    if not path:
        path = tempfile.mkdtemp(prefix="snmap-test-jax-")
        config._snmap_made_cache = path  # removed at the end (runs left hundreds of them in /tmp)
    # pytest-xdist's workers start after this runs in the controller and inherit the variable:
    # every worker reads and writes the one folder
    os.environ["SNMAP_TEST_CACHE"] = path
    os.environ["SNMAP_CACHE_DIR"] = path  # the CLI tests' `main()` sets the same folder
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def pytest_unconfigure(config):
    import shutil

    made = getattr(config, "_snmap_made_cache", None)
    if made:
        shutil.rmtree(made, ignore_errors=True)


# SNMAP_TEST_PROFILE=DIR: for each test, the seconds jax spent tracing and compiling, by function,
# appended as JSON lines to DIR/<worker>.jsonl (docs/performance.md, "Test time"; summarised by
# bench/test_profile.py). Off by default: it only listens to jax's own duration events.
_PROFILE = {"test": None, "rows": {}}


def _on_duration(event, secs, **kw):
    if _PROFILE["test"] is None or "/jax/core/compile/" not in event:
        return
    key = (event.rsplit("/", 1)[-1], kw.get("fun_name", "?"))
    _PROFILE["rows"][key] = _PROFILE["rows"].get(key, 0.0) + secs


def pytest_sessionstart(session):
    if os.environ.get("SNMAP_TEST_PROFILE"):
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(_on_duration)


@pytest.hookimpl(tryfirst=True)  # before the fixtures are set up: their compiles count for the test
def pytest_runtest_setup(item):
    _PROFILE["test"] = item.nodeid


def pytest_runtest_logfinish(nodeid, location):
    path = os.environ.get("SNMAP_TEST_PROFILE")
    if not path or _PROFILE["test"] is None:
        return
    import json
    import pathlib

    d = pathlib.Path(path)
    d.mkdir(parents=True, exist_ok=True)
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    rows = [{"event": e, "fun": f, "s": round(s, 3)} for (e, f), s in sorted(_PROFILE["rows"].items())]
    with open(d / f"{worker}.jsonl", "a") as fh:
        fh.write(json.dumps({"test": nodeid, "compile": rows}) + "\n")
    _PROFILE["rows"] = {}
