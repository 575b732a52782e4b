"""docker-compose.yml is valid and wires the stack as documented (checked without a Docker engine)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from kg_schema.paths import PROJECT_ROOT


def _compose(tmp_path: Path, *args: str, password: str | None) -> subprocess.CompletedProcess:
    tool = shutil.which("docker-compose") or shutil.which("docker")
    if tool is None:
        pytest.fail("docker-compose is needed to validate docker-compose.yml; scripts/setup.sh installs it")
    # An empty env file, so the local .env (which holds the local password) does not leak in.
    empty = tmp_path / "empty.env"
    empty.write_text("")
    env = {k: v for k, v in os.environ.items() if k != "EVENTKG_NEO4J_PASSWORD"}
    if password is not None:
        env["EVENTKG_NEO4J_PASSWORD"] = password
    cmd = [tool] + (["compose"] if tool.endswith("/docker") else [])
    cmd += ["--env-file", str(empty), "-f", str(PROJECT_ROOT / "docker-compose.yml"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=PROJECT_ROOT)


def test_compose_is_valid_and_wired(tmp_path):
    proc = _compose(tmp_path, "config", password="compose-check")
    assert proc.returncode == 0, proc.stderr
    services = yaml.safe_load(proc.stdout)["services"]
    neo = services["neo4j"]
    assert neo["image"] == "neo4j:5.26-community"
    assert "healthcheck" in neo
    assert any("neo4j-data" in str(v) for v in neo["volumes"])
    assert neo["environment"]["NEO4J_AUTH"] == "neo4j/compose-check"
    assert services["migrate"]["depends_on"]["neo4j"]["condition"] == "service_healthy"
    for name, svc in services.items():
        if name not in ("neo4j", "migrate"):
            assert svc["depends_on"]["migrate"]["condition"] == "service_completed_successfully", name
            assert "healthcheck" in svc, name
    # The planner's knowledge comes from kg_api only: no dataset mount, no data folder setting.
    planner = services["planner"]
    assert not planner.get("volumes"), planner.get("volumes")
    assert not any("DATA_DIR" in k for k in planner["environment"]), planner["environment"]


def test_compose_refuses_to_start_without_a_password(tmp_path):
    proc = _compose(tmp_path, "config", "-q", password=None)
    assert proc.returncode != 0
    assert "EVENTKG_NEO4J_PASSWORD" in proc.stderr
