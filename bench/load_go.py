"""The Go peer of `eventkg bench load` (`--peer go`): the same closed loop, from `bench/loadgen`.

The Python generator shares the service's two cores and spends 1.6-3 ms of CPU per answer on
itself (docs/benchmarks.md, "The load generator's own CPU"); a level run by both, one after the
other on the same service, says how much of a latency or a q/s figure is the generator's. The Go
program returns its raw latencies, so both levels are summarised here by the same code.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from collections import Counter
from pathlib import Path
from typing import Any

from bench import harness
from kg_schema.errors import ConfigError
from kg_schema.paths import PROJECT_ROOT

SOURCE = PROJECT_ROOT / "bench" / "loadgen"


def loadgen_binary(cache: Path = PROJECT_ROOT / ".cache" / "loadgen") -> Path:
    """The generator built from its source (once per version of the source)."""
    go = shutil.which("go") or ("/usr/local/go/bin/go" if Path("/usr/local/go/bin/go").exists() else None)
    digest = hashlib.sha256(b"".join((SOURCE / name).read_bytes() for name in ("go.mod", "main.go"))).hexdigest()
    binary = cache / f"eventkg-loadgen-{digest[:12]}"
    if binary.exists():
        return binary
    if go is None:
        raise ConfigError("--peer go needs the go command (Go 1.22+) to build bench/loadgen")
    cache.mkdir(parents=True, exist_ok=True)
    built = subprocess.run([go, "build", "-o", str(binary), "."], cwd=SOURCE, capture_output=True, text=True)
    if built.returncode != 0:
        raise ConfigError(f"building bench/loadgen failed: {built.stderr.strip()}")
    return binary


def write_bodies(bodies: list[dict[str, Any]], path: Path) -> Path:
    path.write_text("".join(json.dumps(body) + "\n" for body in bodies))
    return path


def run_level(binary: Path, url: str, path: str, bodies_file: Path, *, clients: int, seconds: float,
              offset: int, max_requests: int, timeout_s: float, api_key: str | None,
              honour_retry_after: bool) -> tuple[harness.LoadResult, float]:
    """One level by the Go generator: its answers as a LoadResult, and its own CPU seconds."""
    argv = [str(binary), "-url", url.rstrip("/"), "-path", path, "-bodies", str(bodies_file), "-offset", str(offset),
            "-clients", str(clients), "-seconds", str(seconds), "-max-requests", str(max_requests),
            "-timeout", str(timeout_s), f"-retry-after={str(honour_retry_after).lower()}"]
    if api_key:
        argv += ["-api-key", api_key]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=seconds + timeout_s + 60)
    if done.returncode != 0:
        raise ConfigError(f"the Go load generator failed: {done.stderr.strip()}")
    out = json.loads(done.stdout)
    result = harness.LoadResult(out["clients"], completed=out["completed"], errors=out["errors"],
                                seconds=out["seconds"], latencies_ms=out["latencies_ms"],
                                error_latencies_ms=out["error_latencies_ms"], codes=Counter(out["codes"]))
    return result, float(out["cpu_s"])
