"""Several processes (e.g. one per host) running one ``snmap`` command together.

Every process runs the same command line with ``--distributed`` (cluster detected by JAX: Slurm,
Open MPI, Cloud TPU) or with ``--coordinator HOST:PORT --num-processes N --process-id I``. The
episode pool (``envs.rollout.run_episodes``) splits each run's episodes over all processes' devices
and gathers the results, so every process holds the whole run; process 0 alone prints and writes.
The ``--out`` folder must be one folder that every process sees (a shared filesystem): the
finished points a rerun resumes from are read by all processes, and they must agree on them.
"""

from __future__ import annotations

import os
import sys

from sncore.fields import check_range

# commands that split their work over processes; the others run in one process
MULTI_PROCESS_COMMANDS = ("evaluate", "ablation", "sweep")


def use_both_cores():
    """One XLA host device per core (at most 8), so that batched work is sharded across them
    (about 1.8x on 2 cores). Must run before jax is imported."""
    flag = "--xla_force_host_platform_device_count"
    if flag not in os.environ.get("XLA_FLAGS", ""):
        n = max(1, min(os.cpu_count() or 1, 8))
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {flag}={n}").strip()


def add_flags(p):
    """The multi-process flags of the top-level ``snmap`` parser."""
    g = p.add_argument_group("several processes (e.g. one per host)",
                             "run the same command in every process; process 0 prints and writes "
                             f"(commands: {', '.join(MULTI_PROCESS_COMMANDS)}; --out on a shared filesystem)")
    g.add_argument("--distributed", action="store_true",
                   help="join a multi-process run whose processes JAX detects (Slurm, Open MPI, Cloud TPU)")
    g.add_argument("--coordinator", metavar="HOST:PORT", default=None,
                   help="process 0's address, reachable from every process (with --num-processes, --process-id)")
    g.add_argument("--num-processes", type=int, default=None, metavar="N", help="processes in the run")
    g.add_argument("--process-id", type=int, default=None, metavar="I", help="this process: 0 ... N-1")


def check_flags(args):
    """Validate the flags; returns the keyword arguments of ``jax.distributed.initialize`` or None."""
    explicit = [args.coordinator is not None, args.num_processes is not None, args.process_id is not None]
    if not args.distributed and not any(explicit):
        return None
    if args.command not in MULTI_PROCESS_COMMANDS:
        raise ValueError(f"--distributed/--coordinator: only {', '.join(MULTI_PROCESS_COMMANDS)} run in several "
                         f"processes; run {args.command} in one")
    if args.distributed and not any(explicit):
        return {}
    if not all(explicit):
        raise ValueError("--coordinator, --num-processes and --process-id go together (or --distributed alone)")
    host, _, port = args.coordinator.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"--coordinator must be HOST:PORT with PORT in [1, 65535]; got {args.coordinator!r}")
    check_range("--num-processes", args.num_processes, 1, 4096)
    if not 0 <= args.process_id < args.num_processes:
        raise ValueError(f"--process-id must be in [0, {args.num_processes - 1}]; got {args.process_id}")
    return {"coordinator_address": args.coordinator, "num_processes": args.num_processes,
            "process_id": args.process_id}


def start(kwargs):
    """Join the run (before any JAX computation); processes other than 0 print nothing."""
    import jax

    jax.distributed.initialize(**kwargs)
    if jax.process_index() > 0:
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 (open for the process's lifetime)


def is_main() -> bool:
    """True in process 0 (and in a run of one process): the one that prints and writes files."""
    import jax

    return jax.process_index() == 0


def agree(value: int, what: str) -> int:
    """``value`` if every process computed the same one, else a clear error (one line)."""
    import jax

    if jax.process_count() == 1:
        return value
    import numpy as np
    from jax.experimental import multihost_utils

    seen = np.asarray(multihost_utils.process_allgather(np.asarray(value, np.int64)))
    if np.any(seen != seen[0]):
        raise ValueError(f"--out: the processes see different {what} ({seen.tolist()}); "
                         "the output folder must be one folder shared by every process")
    return value
