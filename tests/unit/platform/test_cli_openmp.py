"""`eventkg` makes torch's OpenMP threads wait passively when the machine is busy at its start."""

from __future__ import annotations

import os
import subprocess
import sys

from cli.main import openmp_wait_policy


def test_passive_only_on_a_busy_machine() -> None:
    assert openmp_wait_policy({}, load_1min=2.4, cpus=2) == "PASSIVE"
    assert openmp_wait_policy({}, load_1min=2.0, cpus=2) == "PASSIVE"
    assert openmp_wait_policy({}, load_1min=1.3, cpus=2) is None  # idle: libgomp's default is faster


def test_an_explicit_policy_wins() -> None:
    assert openmp_wait_policy({"OMP_WAIT_POLICY": "ACTIVE"}, load_1min=9.0, cpus=2) is None


def test_importing_the_cli_does_not_load_torch() -> None:
    # libgomp reads the variable once, when torch loads it: cli.main must decide before that.
    probe = "import sys, cli.main; print('torch' in sys.modules)"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False"]
