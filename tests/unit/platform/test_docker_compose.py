"""docker-compose.yml is valid and wires the stack as documented (checked without a Docker engine)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from kg_schema.paths import PROJECT_ROOT


def _compose(tmp_path: Path, *args: str, password: str | None,
             extra_env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    tool = shutil.which("docker-compose") or shutil.which("docker")
    if tool is None:
        pytest.fail("docker-compose is needed to validate docker-compose.yml; scripts/setup.sh installs it")
    # An empty env file, so the local .env (which holds the local password) does not leak in.
    empty = tmp_path / "empty.env"
    empty.write_text("")
    env = {k: v for k, v in os.environ.items() if k != "EVENTKG_NEO4J_PASSWORD"}
    if password is not None:
        env["EVENTKG_NEO4J_PASSWORD"] = password
    env.update(extra_env or {})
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


def test_the_scale_profile_runs_kg_api_replicas_behind_the_proxy(tmp_path):
    proc = _compose(tmp_path, "--profile", "scale", "config", password="compose-check")
    assert proc.returncode == 0, proc.stderr
    services = yaml.safe_load(proc.stdout)["services"]
    replica, proxy, single = services["kg_api_replica"], services["kg_api_lb"], services["kg_api"]
    assert replica["profiles"] == ["scale"] and proxy["profiles"] == ["scale"]
    assert replica["deploy"]["replicas"] == 2
    # Replicas are the single kg_api's twins, publishing no port of their own (the proxy does).
    assert replica["command"] == single["command"] and replica["environment"] == single["environment"]
    assert not replica.get("ports")
    assert proxy["image"].startswith("haproxy:")
    assert proxy["depends_on"]["kg_api_replica"]["condition"] == "service_healthy"
    assert any(p.startswith("127.0.0.1:8101:8100") for p in map(str, proxy["ports"]))
    (mount,) = proxy["volumes"]
    source, target = str(mount).split(":")[:2]
    assert target == "/usr/local/etc/haproxy/haproxy.cfg" and Path(source).is_file()
    config = Path(source).read_text()
    # The proxy finds the replicas by the service's name and checks them on /readyz.
    assert "kg_api_replica:8100" in config and "GET /readyz" in config


def test_the_replica_count_is_a_setting(tmp_path):
    proc = _compose(tmp_path, "--profile", "scale", "config", password="x", extra_env={"EVENTKG_KG_API_REPLICAS": "5"})
    assert proc.returncode == 0, proc.stderr
    assert yaml.safe_load(proc.stdout)["services"]["kg_api_replica"]["deploy"]["replicas"] == 5
