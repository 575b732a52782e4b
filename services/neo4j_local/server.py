"""A Neo4j Community server home assembled from Maven Central jars, started and stopped by pid file.

Layout of a home (default `<repo>/.neo4j`, git-ignored): `lib/` the jars, `conf/neo4j.conf` written
from settings at every start, `data/`, `logs/` (the server's console output in `console.log`), and
`run/neo4j.pid`. Tests use the same `lib/` with a throw-away home on free ports.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from kg_schema.errors import ConfigError, EventKGError

MAIN_CLASS = "org.neo4j.server.CommunityEntryPoint"
ADMIN_CLASS = "org.neo4j.cli.AdminTool"

# The flags Neo4j's own launcher passes on Java 17+ (the server needs the opens for its netty and
# page cache internals).
_JVM_FLAGS = [
    "-XX:+UseG1GC",
    "-XX:-OmitStackTraceInFastThrow",
    "-XX:+UnlockExperimentalVMOptions",
    "-XX:+TrustFinalNonStaticFields",
    "-XX:+DisableExplicitGC",
    "-Djdk.nio.maxCachedBufferSize=1024",
    "-Dio.netty.tryReflectionSetAccessible=true",
    "-Dlog4j2.disable.jmx=true",
    "--add-opens=java.base/java.nio=ALL-UNNAMED",
    "--add-opens=java.base/java.io=ALL-UNNAMED",
    "--add-opens=java.base/sun.nio.ch=ALL-UNNAMED",
    "--add-opens=java.base/java.lang=ALL-UNNAMED",
    "--add-modules=jdk.incubator.vector",
    "--enable-native-access=ALL-UNNAMED",
]


class LocalServerError(EventKGError):
    """The local Neo4j server could not be installed, started or stopped."""


@dataclass(frozen=True)
class ServerStatus:
    running: bool
    pid: int | None
    home: Path
    bolt_uri: str
    browser_url: str | None

    def describe(self) -> str:
        if not self.running:
            return f"neo4j: not running (home {self.home})"
        browser = f", Browser {self.browser_url}" if self.browser_url else ""
        return f"neo4j: running, pid {self.pid}, Bolt {self.bolt_uri}{browser} (home {self.home})"


def java_executable() -> str:
    home = os.environ.get("JAVA_HOME")
    candidate = str(Path(home) / "bin" / "java") if home else shutil.which("java")
    if not candidate or not Path(candidate).exists():
        raise ConfigError("java not found: install a JDK 17 or 21 (Neo4j 5.26 needs one) or set JAVA_HOME")
    return candidate


def java_major_version(java: str) -> int:
    out = subprocess.run([java, "-version"], capture_output=True, text=True, check=False).stderr
    match = re.search(r'version "(\d+)', out)
    if not match:
        raise ConfigError(f"cannot tell the version of {java}: {out.strip()[:200]}")
    return int(match.group(1))


def install_jars(lib_dir: Path, version: str, browser_version: str) -> bool:
    """Resolve the server's jars with Maven into lib_dir. Returns False when they were already there."""
    marker = lib_dir / f".installed-{version}-{browser_version}"
    if marker.exists():
        return False
    mvn = shutil.which("mvn")
    if mvn is None:
        raise ConfigError("mvn not found: install Apache Maven (Debian: apt-get install maven)")
    build = lib_dir.parent / "build"
    build.mkdir(parents=True, exist_ok=True)
    template = resources.files("services.neo4j_local").joinpath("pom.xml").read_text(encoding="utf-8")
    pom = template.replace("@NEO4J_VERSION@", version).replace("@BROWSER_VERSION@", browser_version)
    (build / "pom.xml").write_text(pom, encoding="utf-8")
    staging = lib_dir.with_name(lib_dir.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    cmd = [mvn, "-q", "-B", "-f", str(build / "pom.xml"),
           "org.apache.maven.plugins:maven-dependency-plugin:3.6.1:copy-dependencies",
           f"-DoutputDirectory={staging}", "-DincludeScope=runtime"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-15:])
        raise LocalServerError(f"Maven could not resolve Neo4j {version}:\n{tail}")
    # Swap in whole, so an interrupted install never leaves a half-filled lib/.
    shutil.rmtree(lib_dir, ignore_errors=True)
    staging.rename(lib_dir)
    marker.touch()
    return True


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def size_mb(size: str) -> float:
    """'4g', '512m', '1024k' (JVM and Neo4j memory sizes) -> megabytes."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([kmgt]?)b?\s*", size.lower())
    if not match:
        raise ConfigError(f"not a memory size: {size!r} (expected e.g. 512m or 4g)")
    return float(match.group(1)) * {"": 1 / 2**20, "k": 1 / 1024, "m": 1, "g": 1024, "t": 2**20}[match.group(2)]


def vector_population_buffer_mb(heap: str) -> float:
    return max(16.0, size_mb(heap) / 32)


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A zombie child still answers kill(0); it is not a running server.
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0]
    except (OSError, IndexError):
        return True
    return state != "Z"


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


class LocalNeo4j:
    def __init__(self, home: Path, lib_dir: Path, bolt_port: int, http_port: int,
                 heap: str = "1g", pagecache: str = "512m", browser: bool = True, bolt_tls: Path | None = None):
        self.home = home
        self.lib_dir = lib_dir
        self.bolt_port = bolt_port
        self.http_port = http_port
        self.heap = heap
        self.pagecache = pagecache
        self.browser = browser
        # A folder holding `private.key` and `public.crt` (PEM): Bolt then accepts TLS with them too.
        self.bolt_tls = bolt_tls

    @property
    def bolt_uri(self) -> str:
        return f"bolt://127.0.0.1:{self.bolt_port}"

    @property
    def pid_file(self) -> Path:
        return self.home / "run" / "neo4j.pid"

    @property
    def console_log(self) -> Path:
        return self.home / "logs" / "console.log"

    def browser_available(self) -> bool:
        return any(self.lib_dir.glob("neo4j-browser-*.jar"))

    def _check_installed(self) -> None:
        if not any(self.lib_dir.glob("neo4j-server-*.jar")):
            raise LocalServerError(f"Neo4j is not installed in {self.lib_dir}: run `eventkg neo4j install`")

    def write_config(self) -> None:
        for sub in ("conf", "data", "logs", "run", "plugins", "import"):
            (self.home / sub).mkdir(parents=True, exist_ok=True)
        conf = f"""# Written by eventkg at every start; change the EVENTKG_NEO4J_* settings instead.
server.default_listen_address=127.0.0.1
server.default_advertised_address=127.0.0.1
server.bolt.listen_address=127.0.0.1:{self.bolt_port}
server.bolt.advertised_address=127.0.0.1:{self.bolt_port}
server.http.listen_address=127.0.0.1:{self.http_port}
server.http.advertised_address=127.0.0.1:{self.http_port}
server.http.enabled=true
server.https.enabled=false
dbms.security.auth_enabled=true
server.memory.pagecache.size={self.pagecache}
db.tx_log.rotation.retention_policy=2 files
dbms.usage_report.enabled=false
# Neo4j Browser's product analytics (its "collects product usage data" banner, and its calls out);
# `client.allow_telemetry` in 5.26 (`clients.allow_telemetry` is the older, migrated name).
client.allow_telemetry=false
server.directories.logs={self.home / "logs"}
server.directories.data={self.home / "data"}
server.directories.run={self.home / "run"}
server.directories.plugins={self.home / "plugins"}
server.directories.import={self.home / "import"}
# Vector index population buffers (MB) big enough that a new index is written as few Lucene segments:
# HNSW search runs once per segment, and with the default buffer the fused event index of the full
# graph came out as 45 segments (bare search 10.6 ms p50) instead of 2 (2.9 ms). A Neo4j 5.26
# internal setting; all 8 indexes populate at once, so it is kept to 1/32 of the heap each.
internal.dbms.index.vector.population_ram_buffer_size={vector_population_buffer_mb(self.heap)}
"""
        if self.bolt_tls is not None:
            # OPTIONAL, not REQUIRED: plain connections (the start-up handshake, bolt://) still work,
            # and a client that asks for TLS (bolt+s://, neo4j+s://) gets it.
            conf += f"""dbms.ssl.policy.bolt.enabled=true
dbms.ssl.policy.bolt.base_directory={self.bolt_tls}
dbms.ssl.policy.bolt.private_key=private.key
dbms.ssl.policy.bolt.public_certificate=public.crt
dbms.ssl.policy.bolt.client_auth=NONE
server.bolt.tls_level=OPTIONAL
"""
        (self.home / "conf" / "neo4j.conf").write_text(conf, encoding="utf-8")

    def _java_cmd(self, main: str, *args: str, heap: str | None = None) -> list[str]:
        java = java_executable()
        if java_major_version(java) < 17:
            raise ConfigError(f"{java} is older than Java 17, which Neo4j 5.26 needs")
        mem = [f"-Xms{heap}", f"-Xmx{heap}"] if heap else []
        return [java, *mem, *_JVM_FLAGS, "-cp", f"{self.lib_dir}/*", main, *args]

    def _env(self) -> dict[str, str]:
        return {**os.environ, "NEO4J_HOME": str(self.home), "NEO4J_CONF": str(self.home / "conf")}

    def set_initial_password(self, password: str) -> bool:
        """Sets the password before the first start; False when the database already has users."""
        if (self.home / "data" / "dbms" / "auth.ini").exists() or (self.home / "data" / "databases").exists():
            return False
        # "--" ends the options: a generated password may start with "-" (token_urlsafe), read as an option.
        self.admin("dbms", "set-initial-password", "--", password, heap="256m", what="setting the initial password")
        return True

    def admin(self, *args: str, heap: str = "256m", what: str = "neo4j-admin",
              stdout: int | None = None) -> subprocess.CompletedProcess:
        """Runs neo4j-admin (`org.neo4j.cli.AdminTool`) against this home; raises with its output on failure.

        Output is captured unless `stdout` is given (e.g. to stream the import tool's progress).
        """
        self._check_installed()
        self.write_config()
        capture = stdout is None
        proc = subprocess.run(self._java_cmd(ADMIN_CLASS, *args, heap=heap), capture_output=capture,
                              stdout=stdout, stderr=None if capture else subprocess.STDOUT, text=True,
                              env=self._env(), check=False)
        if proc.returncode != 0:
            output = (proc.stdout or "") + (proc.stderr or "")
            raise LocalServerError(f"{what} failed (exit {proc.returncode}){': ' + output[-1500:] if output else ''}")
        return proc

    def running_pid(self) -> int | None:
        try:
            pid = int(self.pid_file.read_text().strip())
        except (OSError, ValueError):
            return None
        if _pid_alive(pid) and MAIN_CLASS in _cmdline(pid):
            return pid
        return None

    def status(self) -> ServerStatus:
        pid = self.running_pid()
        browser = f"http://127.0.0.1:{self.http_port}/browser/" if self.browser_available() else None
        return ServerStatus(pid is not None, pid, self.home, self.bolt_uri, browser)

    def log_tail(self, lines: int = 30) -> str:
        try:
            return "\n".join(self.console_log.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return "(no console log)"

    def start(self, timeout: float = 120.0) -> ServerStatus:
        if self.running_pid() is not None:
            return self.status()
        self._check_installed()
        for port in (self.bolt_port, self.http_port):
            if _port_open(port):
                raise LocalServerError(f"port {port} on 127.0.0.1 is already in use by another process")
        self.write_config()
        cmd = self._java_cmd(MAIN_CLASS, f"--home-dir={self.home}", f"--config-dir={self.home / 'conf'}",
                             heap=self.heap)
        with open(self.console_log, "ab") as log:
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                    env=self._env(), start_new_session=True)
        self.pid_file.write_text(str(proc.pid))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                self.pid_file.unlink(missing_ok=True)
                raise LocalServerError(f"Neo4j exited with code {proc.returncode}; log tail:\n{self.log_tail()}")
            if _port_open(self.bolt_port) and self._bolt_handshake():
                return self.status()
            time.sleep(0.5)
        self.stop()
        raise LocalServerError(f"Neo4j did not answer on Bolt within {timeout:.0f}s; log tail:\n{self.log_tail()}")

    def _bolt_handshake(self) -> bool:
        """True once the Bolt connector speaks the protocol (the port opens a little before)."""
        try:
            with socket.create_connection(("127.0.0.1", self.bolt_port), timeout=2) as s:
                s.sendall(b"\x60\x60\xb0\x17" + b"\x00\x00\x04\x05" + b"\x00" * 12)
                return len(s.recv(4)) == 4
        except OSError:
            return False

    def stop(self, timeout: float = 60.0) -> bool:
        """Stops the server this home started; False when none was running."""
        pid = self.running_pid()
        if pid is None:
            self.pid_file.unlink(missing_ok=True)
            return False
        os.kill(pid, signal.SIGTERM)
        deadline = time.monotonic() + timeout
        while _pid_alive(pid) and time.monotonic() < deadline:
            time.sleep(0.2)
        if _pid_alive(pid):
            os.kill(pid, signal.SIGKILL)
            while _pid_alive(pid):
                time.sleep(0.1)
        with contextlib.suppress(ChildProcessError):  # reap our own child, so no zombie lingers
            os.waitpid(pid, os.WNOHANG)
        self.pid_file.unlink(missing_ok=True)
        return True
