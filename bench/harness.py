"""Helpers shared by the `eventkg bench ...` benchmarks: percentiles, local servers, bounded load loops.

Every load loop here is bounded twice (a request count and a wall-clock budget) and the servers it
starts listen on 127.0.0.1 only, so a benchmark always stops by itself and never leaves the machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import statistics
import subprocess
import threading
import time
from collections import Counter
from collections.abc import Awaitable, Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

import httpx

from services.neo4j_local.server import free_port  # noqa: F401  (re-exported for the benches)

T = TypeVar("T")


def percentile(values: Sequence[float], q: float) -> float:
    """Nearest-rank percentile (q in 0..100) of a non-empty sequence."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))]


def summary_ms(values: Sequence[float]) -> dict[str, float | int]:
    """p50/p90/p99/mean/max of latencies already in milliseconds, rounded for reports."""
    if not values:
        return {"n": 0}
    return {"n": len(values), "p50": round(percentile(values, 50), 2), "p90": round(percentile(values, 90), 2),
            "p99": round(percentile(values, 99), 2), "mean": round(statistics.fmean(values), 2),
            "max": round(max(values), 2)}


@contextlib.contextmanager
def serve_app_in_thread(app: Any, timeout_s: float = 120.0, what: str = "the app") -> Iterator[str]:
    """An ASGI app under uvicorn in a daemon thread, on a socket bound to a free loopback port."""
    import uvicorn

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout_s
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError(f"{what} did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(timeout=30)
        sock.close()


@contextlib.contextmanager
def serve_subprocess(argv: Sequence[str], port: int, *, env: dict[str, str] | None = None,
                     ready_path: str = "/healthz", timeout_s: float = 180.0,
                     what: str = "the service") -> Iterator[str]:
    """Run a server command listening on 127.0.0.1:`port`; yield its URL once `ready_path` answers 200.

    A separate process, so the benchmark's own client work does not share the server's GIL. The
    process is terminated (then killed) on exit; its stderr is kept in a temporary file and quoted
    when it fails to come up.
    """
    import tempfile

    url = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryFile() as log:
        proc = subprocess.Popen(list(argv), env=env, stdout=subprocess.DEVNULL, stderr=log)
        try:
            deadline = time.monotonic() + timeout_s
            while True:
                if proc.poll() is not None:
                    log.seek(0)
                    tail = log.read().decode(errors="replace")[-3000:]
                    raise RuntimeError(f"{what} exited with {proc.returncode} before it was ready:\n{tail}")
                try:
                    if httpx.get(url + ready_path, timeout=2).status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{what} was not ready at {url}{ready_path} within {timeout_s:.0f} s")
                time.sleep(0.25)
            yield url
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(timeout=10)


def child_env(**overrides: str) -> dict[str, str]:
    return {**os.environ, **overrides}


@dataclass
class LoadResult:
    """One closed-loop run: `concurrency` callers, each sending its next request when the last returns."""

    concurrency: int
    completed: int = 0
    errors: int = 0
    seconds: float = 0.0
    latencies_ms: list[float] = field(default_factory=list)
    error_latencies_ms: list[float] = field(default_factory=list)
    codes: Counter[str] = field(default_factory=Counter)  # HTTP status (or exception name) -> count

    @property
    def qps(self) -> float:
        return self.completed / self.seconds if self.seconds > 0 else 0.0

    def report(self) -> dict[str, Any]:
        return {"concurrency": self.concurrency, "requests": self.completed, "errors": self.errors,
                "seconds": round(self.seconds, 2), "qps": round(self.qps, 1),
                "latency_ms": summary_ms(self.latencies_ms)}


Answer = bool | int | tuple[int, float]  # success, or an HTTP status, or (status, seconds to pause after it)


def _outcome(answer: Answer, result: LoadResult) -> tuple[bool, float]:
    """A call's answer -> (success, pause); an HTTP status is also counted in `result.codes`."""
    if isinstance(answer, bool):
        return answer, 0.0
    status, pause = answer if isinstance(answer, tuple) else (answer, 0.0)
    result.codes[str(status)] += 1
    return 200 <= status < 300, pause


async def closed_loop_async(call: Callable[[T], Awaitable[Answer]], items: Sequence[T], concurrency: int,
                            max_requests: int, max_seconds: float) -> LoadResult:
    """`concurrency` coroutines cycling through `items` until `max_requests` or `max_seconds`.

    `call(item)` returns True on success, or the HTTP status it got (2xx a success, counted by code),
    or (status, pause): that caller then waits `pause` seconds, untimed, before its next request (a
    client honouring Retry-After); an exception or False counts as an error.
    """
    result = LoadResult(concurrency)
    if not items:
        return result
    issued = 0
    started = time.perf_counter()
    deadline = started + max_seconds

    async def worker() -> None:
        nonlocal issued
        while issued < max_requests and time.perf_counter() < deadline:
            item = items[issued % len(items)]
            issued += 1
            t0 = time.perf_counter()
            pause = 0.0
            try:
                ok, pause = _outcome(await call(item), result)
            except Exception as exc:  # a benchmark counts failures; it does not stop on them
                result.codes[type(exc).__name__] += 1
                ok = False
            elapsed = (time.perf_counter() - t0) * 1000
            if ok:
                result.completed += 1
                result.latencies_ms.append(elapsed)
            else:
                result.errors += 1
                result.error_latencies_ms.append(elapsed)
            if pause > 0:
                await asyncio.sleep(min(pause, max(0.0, deadline - time.perf_counter())))

    await asyncio.gather(*(worker() for _ in range(concurrency)))
    result.seconds = time.perf_counter() - started
    return result


def closed_loop_threads(call: Callable[[T], bool], items: Sequence[T], concurrency: int,
                        max_requests: int, max_seconds: float) -> LoadResult:
    """closed_loop_async for a blocking `call`: `concurrency` threads."""
    result = LoadResult(concurrency)
    if not items:
        return result
    lock = threading.Lock()
    issued = 0
    started = time.perf_counter()
    deadline = started + max_seconds

    def worker() -> None:
        nonlocal issued
        while True:
            with lock:
                if issued >= max_requests or time.perf_counter() >= deadline:
                    return
                item = items[issued % len(items)]
                issued += 1
            t0 = time.perf_counter()
            try:
                ok = call(item)
            except Exception:  # as above
                ok = False
            elapsed = (time.perf_counter() - t0) * 1000
            with lock:
                if ok:
                    result.completed += 1
                    result.latencies_ms.append(elapsed)
                else:
                    result.errors += 1

    with ThreadPoolExecutor(max_workers=concurrency, thread_name_prefix="bench") as pool:
        for future in [pool.submit(worker) for _ in range(concurrency)]:
            future.result()
    result.seconds = time.perf_counter() - started
    return result
