"""The Go client (clients/go): `go test ./...` (its types against the committed OpenAPI documents,
and its live tests) passes against the live services with nothing skipped, as does its example."""

from __future__ import annotations

import re
import shutil

import pytest

from tests.integration.clients.clients_harness import CLIENTS, Live, go_summary, run_child

GO = CLIENTS / "go"
pytestmark = pytest.mark.integration


def _go() -> str:
    # The official tarball's place, for a PATH that lacks it.
    go = shutil.which("go") or shutil.which("go", path="/usr/local/go/bin")
    if go is None:
        pytest.fail("go is needed (1.22+): install it, then run scripts/setup.sh")
    return go


def test_go_test_against_live_services(live: Live) -> None:
    proc = run_child([_go(), "test", "-count=1", "-v", "./..."], GO, live.env())
    summary = go_summary(proc.stdout)
    assert proc.returncode == 0 and summary.failed == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    assert re.search(r"^ok\s+github.com/vln-eventkg/vln-eventkg/clients/go\s", proc.stdout, re.M), proc.stdout[-3000:]
    assert summary.skipped == 0, proc.stdout[-3000:]
    assert summary.passed >= 30, f"only {summary.passed} Go tests and subtests passed"


def test_example_agent_loop_replans_and_finishes(live: Live) -> None:
    proc = run_child([_go(), "run", "./examples/agentloop"], GO, live.env())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert any(line.startswith("step 1: failed") for line in lines), proc.stdout
    assert any(line.startswith("step 1: replanned -> ") for line in lines), proc.stdout
    assert lines[-1].startswith("done after "), proc.stdout
