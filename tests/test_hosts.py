"""Several processes running one command (``jax.distributed``): the same results as one process."""

import json
import os
import socket
import subprocess
import sys

import pytest

from experiments.cli import main

ARGS = ["evaluate", "--methods", "astar", "--episodes", "5", "--batch", "3", "--seed", "2"]


def _two_processes(outs, timeout=300):
    """Run ARGS in 2 processes (2 XLA host devices each: 4 devices, 5 episodes, so one device
    has none); returns [(exit code, stdout, stderr)] for process 0 and 1."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    procs = [subprocess.Popen([sys.executable, "-m", "experiments.cli", "--coordinator", f"127.0.0.1:{port}",
                               "--num-processes", "2", "--process-id", str(i), *ARGS, "--out", str(outs[i])],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for i in range(2)]
    res = []
    try:  # a process waiting for the other must fail the test, not hang it
        for p in procs:
            out, err = p.communicate(timeout=timeout)
            res.append((p.returncode, out, err))
    finally:
        for p in procs:
            p.kill()
    return res


@pytest.mark.slow
def test_two_processes_give_the_results_of_one(tmp_path, capsys):
    one, shared = tmp_path / "one", tmp_path / "shared"
    assert main(ARGS + ["--out", str(one)]) == 0
    (rc0, out0, err0), (rc1, out1, err1) = _two_processes([shared, shared])
    assert rc0 == 0 and rc1 == 0, err0[-2000:] + err1[-2000:]
    assert (shared / "episodes.csv").read_text() == (one / "episodes.csv").read_text()
    assert json.loads((shared / "results.json").read_text())["methods"] == \
        json.loads((one / "results.json").read_text())["methods"]
    # process 0 prints the table and shows the progress; process 1 neither
    assert "| astar |" in out0 and "| astar |" not in out1 and "astar seed 2" in err0 and "ep/s" not in err1
    # an output folder that the processes do not share: a clear error in both, not a hang
    (rc0, _, err0), (rc1, _, err1) = _two_processes([shared, tmp_path / "elsewhere"])
    assert rc0 == rc1 == 2 and "--out" in err0 and "shared" in err1


@pytest.mark.parametrize("argv,field", [
    (["--coordinator", "localhost", "--num-processes", "2", "--process-id", "0"], "--coordinator"),
    (["--coordinator", "localhost:1", "--num-processes", "0", "--process-id", "0"], "--num-processes"),
    (["--coordinator", "localhost:1", "--num-processes", "2", "--process-id", "2"], "--process-id"),
    (["--coordinator", "localhost:1"], "--num-processes"),
])
def test_bad_process_flags_name_the_field(argv, field, tmp_path, capsys):
    assert main(argv + ARGS + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert field in err and "error" in err


def test_commands_that_run_in_one_process_refuse_the_process_flags(capsys):
    assert main(["--distributed", "render", "--out", "x.gif"]) == 2
    assert "run render in one" in capsys.readouterr().err
