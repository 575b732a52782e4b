"""The local Neo4j manager: install is a no-op the second time; start/stop/status by pid file."""

from __future__ import annotations

import subprocess
import sys

import httpx
import neo4j
import pytest

from kg_schema.paths import PROJECT_ROOT
from services.neo4j_local.server import LocalNeo4j, LocalServerError, free_port, install_jars

pytestmark = pytest.mark.integration
LIB = PROJECT_ROOT / ".neo4j" / "lib"
PASSWORD = "-local-test-pw"  # a leading "-", as token_urlsafe may give: not read as an option


@pytest.fixture
def server(tmp_path):
    if not any(LIB.glob("neo4j-server-*.jar")):
        pytest.fail("local Neo4j jars missing: run `eventkg neo4j install`")
    srv = LocalNeo4j(home=tmp_path / "home", lib_dir=LIB, bolt_port=free_port(), http_port=free_port(),
                     heap="512m", pagecache="128m")
    srv.set_initial_password(PASSWORD)
    yield srv
    srv.stop()


def test_install_twice_fetches_nothing():
    assert install_jars(LIB, "5.26.30", "5.24.0") is False


def test_start_status_stop(server):
    assert not server.status().running
    status = server.start(timeout=180)
    assert status.running and status.pid
    with neo4j.GraphDatabase.driver(server.bolt_uri, auth=("neo4j", PASSWORD)) as driver:
        assert driver.execute_query("RETURN 1 AS x")[0][0]["x"] == 1
    assert server.start().pid == status.pid  # already running: the same process, no second server
    assert httpx.get(status.browser_url, timeout=10).status_code == 200
    assert server.stop() is True
    assert not server.status().running
    assert server.stop() is False


def test_stop_leaves_other_processes_alone(server, tmp_path):
    # A stale pid file naming some other process must not make `stop` kill it.
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        server.write_config()
        server.pid_file.write_text(str(other.pid))
        assert server.stop() is False
        assert other.poll() is None
    finally:
        other.kill()


def test_start_failure_reports_log_tail(server):
    with socket_bound(server.bolt_port), pytest.raises(LocalServerError, match="already in use"):
        server.start(timeout=30)


def test_cli_status_exit_code_when_stopped(tmp_path):
    env_home = tmp_path / "cli-home"
    proc = subprocess.run([sys.executable, "-m", "cli", "neo4j", "status"], capture_output=True,
                          text=True, env={**__import__("os").environ, "EVENTKG_NEO4J_HOME": str(env_home)})
    assert proc.returncode == 3
    assert "not running" in proc.stdout


class socket_bound:
    def __init__(self, port: int):
        import socket

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.sock.close()
