"""The TypeScript client (clients/typescript): its generated types are those of the committed
OpenAPI documents, and its own tests (`npm test`, node's test runner) pass against the live services,
as does its example agent loop."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from tests.integration.clients.clients_harness import CLIENTS, Live, node_summary, run_child

TS = CLIENTS / "typescript"
pytestmark = pytest.mark.integration


def _node_ready() -> None:
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.fail("node and npm are needed (Node 20+): install them, then run scripts/setup.sh")
    if not (TS / "node_modules" / ".bin" / "openapi-typescript").exists():
        pytest.fail("clients/typescript/node_modules is missing: run scripts/setup.sh (npm ci)")


@pytest.mark.parametrize(("document", "generated"), [("openapi.json", "kg-api.ts"),
                                                       ("openapi-planner.json", "planner.ts")])
def test_generated_types_are_current(document: str, generated: str, tmp_path: Path) -> None:
    _node_ready()
    out = tmp_path / generated
    subprocess.run([str(TS / "node_modules" / ".bin" / "openapi-typescript"), f"../../docs/{document}",
                    "--default-non-nullable", "false", "-o", str(out)], cwd=TS, check=True, capture_output=True)
    committed = (TS / "src" / "generated" / generated).read_text()
    assert out.read_text() == committed, (
        f"clients/typescript/src/generated/{generated} is stale: run `npm run generate` in clients/typescript")


def test_npm_test_against_live_services(live: Live) -> None:
    _node_ready()
    proc = run_child(["npm", "test", "--silent"], TS, live.env())
    summary = node_summary(proc.stdout)
    assert proc.returncode == 0 and summary.failed == 0, proc.stdout[-6000:] + proc.stderr[-3000:]
    assert summary.skipped == 0, proc.stdout[-3000:]
    assert summary.passed >= 23, f"only {summary.passed} TypeScript tests passed"


def test_example_agent_loop_replans_and_finishes(live: Live) -> None:
    _node_ready()
    proc = run_child(["npm", "run", "--silent", "example"], TS, live.env())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert any(line.startswith("step 1: failed") for line in lines), proc.stdout
    assert any(line.startswith("step 1: replanned -> ") for line in lines), proc.stdout
    assert lines[-1].startswith("done after "), proc.stdout
