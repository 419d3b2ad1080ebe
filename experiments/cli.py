"""snmap: batched evaluation of SocialNav-Map and its baselines on synthetic social-navigation episodes."""

from __future__ import annotations

import argparse
import os
import sys

from experiments.hosts import use_both_cores


def _quiet_xla():
    # Must happen before jax is imported. Loading a program from the compile cache makes XLA:CPU log
    # three harmless lines (a feature-name mismatch, "+prefer-no-gather") at ERROR level; the
    # C++ log threshold hides them. Python errors are unaffected; set TF_CPP_MIN_LOG_LEVEL=0 to
    # see XLA's logs again.
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def build_parser() -> argparse.ArgumentParser:
    from experiments import (
        ablation,
        bench,
        compare,
        departures,
        evaluate,
        hosts,
        predict_eval,
        render,
        sweep,
        train_ppo,
        verify,
    )

    p = argparse.ArgumentParser(prog="snmap", description=__doc__)
    hosts.add_flags(p)
    sub = p.add_subparsers(dest="command", required=True)
    bench.add_parser(sub)
    evaluate.add_parser(sub)
    ablation.add_parser(sub)
    departures.add_parser(sub)
    sweep.add_parser(sub)
    render.add_parser(sub)
    predict_eval.add_parser(sub)
    train_ppo.add_parser(sub)
    compare.add_parser(sub)
    verify.add_parser(sub)
    return p


def _compilation_cache():
    # Compiled programs are kept on disk, so a second run of the same command skips most of
    # the compile time. SNMAP_CACHE_DIR sets the folder; an empty value turns it off.
    path = os.environ.get("SNMAP_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "snmap", "jax"))
    if not path:
        return
    import jax

    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv=None) -> int:
    use_both_cores()
    _quiet_xla()
    _compilation_cache()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        from experiments import hosts

        dist = hosts.check_flags(args)
        if dist is not None:
            hosts.start(dist)
        return int(args.func(args) or 0)
    except ValueError as e:  # configuration and input errors: one clear line, no traceback
        print(f"snmap {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: finished files are complete (written atomically)
        print(f"\nsnmap {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        from experiments.files import OutLock

        OutLock.release_all()


if __name__ == "__main__":
    sys.exit(main())
