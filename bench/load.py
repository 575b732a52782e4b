"""`eventkg bench load`: a closed-loop load on a running kg_api or planner, per client count.

`clients` coroutines each send their next request as soon as the last one is answered, for
`seconds` (and at most `max_requests`), each client on its own keep-alive connection. What is sent is a *mix*:

- `retrieve` (kg_api's default): `POST /v1/retrieve`, fused, k 5, with novel texts: held-out subtask
  texts behind a filler word ("then ...", "now ..."), so practically none is an event's text and the
  service runs its model for each (a text repeats only after the whole list, longer than the
  default query cache of 10,000);
- `start`: `POST /v1/retrieve/start` with held-out coarse instructions;
- `plan` (the planner's default): `POST /v1/plan/next`, kg policy, planS on ALFRED: held-out goals
  step by step with their expert history (both the start and the subtask retrieval paths).

Which service `--url` is, is read from its OpenAPI document when no mix is named. Latency is over
the 2xx answers; every answer is counted by status in `codes` (an early 503/429 from the admission
queue is an answer, not a hang), and a client told to back off waits its Retry-After before it sends
again, as a well-behaved client does (`--no-retry-after`: at once). The machine's load average is
printed beside each level: on a shared machine it says what the figures are worth. So is the CPU
each level cost (`cpu_s`, and per 2xx answer `cpu_ms_per_answer`): this load generator's own, and
that of every process named with `watch_pids` (the service's worker, Neo4j): on a machine shared
with the generator, a level whose q/s falls while the generator's CPU per answer grows lost its
throughput to the generator, not to the service.

When the service sends `Server-Timing` (kg_api with `EVENTKG_SERVER_TIMING=true`), each level also
has `stages_ms`: per stage, the distribution of its milliseconds over the 2xx answers, with `client`
(the whole request as this client saw it) and `outside_app` (client minus the app's own time: HTTP,
uvicorn, the client itself) beside the service's stages.

With `peer="go"` every level is run a second time, right after, by the Go generator of
`bench/loadgen` on the next texts (`peer_levels`, the same keys but no stages): how much of a
figure is this generator's own cost on the shared cores.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import os
import random
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import httpx

from bench import harness
from kg_schema.graph import Dataset
from kg_schema.paths import DEFAULT_DATA_DIR
from services.web.timing import parse_header

Mix = Literal["retrieve", "start", "plan"]
MIXES: dict[str, str] = {"retrieve": "/v1/retrieve", "start": "/v1/retrieve/start", "plan": "/v1/plan/next"}
FILLERS = ("then ", "now ", "next, ", "after that, ")


@dataclass(frozen=True)
class LoadOptions:
    url: str
    clients: tuple[int, ...] = (50,)
    seconds: float = 60.0
    mix: Mix | None = None                  # None: retrieve for kg_api, plan for the planner
    data_dir: Path = DEFAULT_DATA_DIR
    split: str = "valid_seen"               # held-out split the request texts come from
    datasets: tuple[Dataset, ...] = tuple(Dataset)
    max_requests: int = 10_000_000          # a second bound besides `seconds`
    warmup: int = 50                        # untimed requests before the first level
    timeout_s: float = 30.0                 # per request: a hung request is an error, not a stall
    api_key: str | None = None
    seed: int | None = None                 # the order of the requests; None: a new one each run
    honour_retry_after: bool = True         # a client told 503/429 + Retry-After waits before its next request
    watch_pids: tuple[int, ...] = ()        # processes whose CPU seconds each level reports (service, Neo4j)
    peer: Literal["go"] | None = None       # also run each level by the Go generator (bench/load_go.py)


def detect_mix(url: str, api_key: str | None = None) -> Mix:
    """retrieve for a kg_api, plan for a planner: whichever operation its OpenAPI document has."""
    response = httpx.get(url.rstrip("/") + "/openapi.json", headers=_headers(api_key), timeout=10)
    response.raise_for_status()
    paths = response.json().get("paths", {})
    if MIXES["plan"] in paths:
        return "plan"
    if MIXES["retrieve"] in paths:
        return "retrieve"
    raise ValueError(f"{url} is neither kg_api nor the planner (no {MIXES['retrieve']} or {MIXES['plan']})")


def _headers(api_key: str | None) -> dict[str, str]:
    return {"X-API-Key": api_key} if api_key else {}


_SOURCE_SAMPLE = re.compile(r'^kg_api_embedding_texts_total\{source="(\w+)"\} ([0-9.e+]+)$', re.MULTILINE)


def embedding_sources(url: str, api_key: str | None = None) -> dict[str, float] | None:
    """kg_api's count of query texts by where their vector came from (model, cache, stored) so far,
    from its /metrics; None for a service without that counter (the planner)."""
    try:
        response = httpx.get(url.rstrip("/") + "/metrics", headers=_headers(api_key), timeout=10)
    except httpx.HTTPError:
        return None
    found = {source: float(n) for source, n in _SOURCE_SAMPLE.findall(response.text)} if response.is_success else {}
    return found or None


def sources_used(before: dict[str, float] | None, after: dict[str, float] | None) -> dict[str, Any]:
    """The level's texts by source: a 'novel' text answered from the query cache shows here (a run
    after another against the same server meets texts the last one sent)."""
    if before is None or after is None:
        return {}
    return {"embedding_texts": {source: int(after[source] - before.get(source, 0.0)) for source in sorted(after)}}


def novel_texts(held_out: dict[Dataset, list[str]], seed: int | None) -> list[str]:
    """Every held-out text behind every filler, shuffled with `seed`: distinct, and no event's text."""
    texts = [filler + text for dataset in sorted(held_out) for text in held_out[dataset] for filler in FILLERS]
    random.Random(seed).shuffle(texts)
    return texts


def request_bodies(opts: LoadOptions, mix: Mix) -> list[dict[str, Any]]:
    from bench.retrieval_inputs import held_out_texts

    if mix == "plan":
        from bench.planner import plan_bodies

        bodies = plan_bodies(opts.data_dir, opts.split, mode="planS", limit=None)
        random.Random(opts.seed).shuffle(bodies)
    elif mix == "retrieve":
        bodies = [{"text": t, "k": 5, "mode": "fused", "successors": 5}
                  for t in novel_texts(held_out_texts(opts.data_dir, opts.split, opts.datasets), opts.seed)]
    else:
        bodies = [{"task": t, "k": 5, "mode": "fused"} for t in _task_texts(opts)]
    if not bodies:
        raise ValueError(f"no request could be built from {opts.data_dir}/{opts.split}")
    return bodies


def _task_texts(opts: LoadOptions) -> list[str]:
    from services.ingest.readers import read_dataset

    texts: set[str] = set()
    for dataset in opts.datasets:
        records, _ = read_dataset(dataset, opts.data_dir, opts.split)
        texts.update(r.text.strip() for r in records if r.text.strip())
    ordered = sorted(texts)
    random.Random(opts.seed).shuffle(ordered)
    return ordered


def _pause(response: httpx.Response) -> float:
    """Seconds a well-behaved client waits after a 503/429 (its Retry-After), else 0."""
    if response.status_code not in (429, 503):
        return 0.0
    try:
        return max(0.0, float(response.headers.get("retry-after", "0")))
    except ValueError:
        return 0.0


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def cpu_seconds(pid: int | None = None) -> float | None:
    """User + system CPU seconds of a process so far (None: this one); None when it is gone or not
    readable (another OS than Linux)."""
    if pid is None:
        return time.process_time()
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()  # the name before ')' may hold spaces
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def cpu_snapshot(pids: tuple[int, ...]) -> dict[str, float | None]:
    return {"load_generator": cpu_seconds(), **{str(pid): cpu_seconds(pid) for pid in pids}}


def cpu_used(before: dict[str, float | None], after: dict[str, float | None],
             answers: int) -> dict[str, dict[str, float]]:
    """CPU seconds per process between two snapshots, and per 2xx answer in milliseconds."""
    used = {name: after[name] - start for name, start in before.items()  # type: ignore[operator]
            if start is not None and after.get(name) is not None}
    return {"cpu_s": {name: round(s, 2) for name, s in used.items()},
            "cpu_ms_per_answer": {name: round(s * 1000 / answers, 2) for name, s in used.items()} if answers else {}}


def stage_summary(timings: list[tuple[float, dict[str, float]]]) -> dict[str, Any]:
    """[(client ms, {stage: ms})] -> per stage its summary; a stage missing from an answer counts 0 there."""
    if not timings:
        return {}
    names = ["client", "outside_app", *list(dict.fromkeys(name for _, spans in timings for name in spans))]
    columns: dict[str, list[float]] = {name: [] for name in names}
    for client_ms, spans in timings:
        row = {"client": client_ms, "outside_app": client_ms - spans.get("app", 0.0), **spans}
        for name in names:
            columns[name].append(row.get(name, 0.0))
    return {name: harness.summary_ms(values) for name, values in columns.items()}


def level_report(result: harness.LoadResult, load_before: list[float],
                 timings: list[tuple[float, dict[str, float]]] | None = None,
                 cpu: dict[str, dict[str, float]] | None = None,
                 sources: dict[str, Any] | None = None) -> dict[str, Any]:
    """The keys of one level: requests (answered or failed), errors (non-2xx or no answer), qps (2xx
    per second), latency_ms over the 2xx, codes by status, the load average around it and, measured,
    the CPU it cost."""
    latency = harness.summary_ms(result.latencies_ms)
    rejected = harness.summary_ms(result.error_latencies_ms)
    stages = {"stages_ms": stage_summary(timings)} if timings else {}
    return {
        "clients": result.concurrency,
        "seconds": round(result.seconds, 2),
        "requests": result.completed + result.errors,
        "errors": result.errors,
        "qps": round(result.qps, 1),
        "latency_ms": latency,
        "error_latency_ms": rejected,
        "codes": dict(sorted(result.codes.items())),
        "load_average": {"before": load_before, "after": load_average()},
        **(cpu or {}),
        **(sources or {}),
        **stages,
    }


async def _run(opts: LoadOptions, mix: Mix, bodies: list[dict[str, Any]],
               peer: tuple[Path, Path] | None = None) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The levels, and with `peer` (the Go generator and its bodies file) each level again by it."""
    path = MIXES[mix]
    peer_reports: list[dict[str, Any]] = []
    most = max(opts.clients)
    # One connection per client, each in its own pool: httpcore's pool scans every connection it
    # holds for each request, so one pool of 32 cost this generator 2.3x the CPU per answer of one of
    # 8 on the cores it shares with the service (docs/benchmarks.md, "The load generator's own CPU").
    limits = httpx.Limits(max_connections=1, max_keepalive_connections=1)
    async with contextlib.AsyncExitStack() as stack:
        idle: asyncio.LifoQueue[httpx.AsyncClient] = asyncio.LifoQueue()
        for _ in range(most):
            idle.put_nowait(await stack.enter_async_context(httpx.AsyncClient(
                base_url=opts.url.rstrip("/"), timeout=opts.timeout_s, limits=limits, headers=_headers(opts.api_key))))

        timings: list[tuple[float, dict[str, float]]] = []

        async def one(body: dict[str, Any]) -> tuple[int, float]:
            client = idle.get_nowait()  # never empty: at most `most` requests are in flight
            start = time.perf_counter()
            try:
                response = await client.post(path, json=body)
            finally:
                idle.put_nowait(client)
            header = response.headers.get("server-timing")
            if header and response.is_success:
                timings.append(((time.perf_counter() - start) * 1000, parse_header(header)))
            return response.status_code, _pause(response) if opts.honour_retry_after else 0.0

        warm = bodies[-opts.warmup:] if opts.warmup else []
        await harness.closed_loop_async(one, warm, min(4, most), len(warm), max(10.0, opts.seconds))
        reports = []
        offset = 0
        for clients in opts.clients:
            # Each level goes on where the last one stopped: a text the service has just seen would
            # come from its query cache, not the model.
            rotated = bodies[offset:] + bodies[:offset]
            timings.clear()
            around = _Around(opts)
            result = await harness.closed_loop_async(one, rotated, clients, opts.max_requests, opts.seconds)
            reports.append(around.report(result, list(timings)))
            offset = (offset + result.completed + result.errors) % len(bodies)
            if peer is not None:
                report, sent = _peer_level(opts, path, peer, clients, offset)
                peer_reports.append(report)
                offset = (offset + sent) % len(bodies)
    return reports, peer_reports


class _Around:
    """What a level reports beside its answers, read before it starts and after it ends: the load
    average, the CPU of the generator and the watched processes, kg_api's query texts by source."""

    def __init__(self, opts: LoadOptions) -> None:
        self.opts = opts
        self.load = load_average()
        self.cpu = cpu_snapshot(opts.watch_pids)
        self.sources = embedding_sources(opts.url, opts.api_key)

    def report(self, result: harness.LoadResult, timings: list[tuple[float, dict[str, float]]] | None = None,
               generator_cpu_s: float | None = None) -> dict[str, Any]:
        """generator_cpu_s: the CPU of a generator in another process (the Go peer), instead of this one's."""
        before, after = self.cpu, cpu_snapshot(self.opts.watch_pids)
        if generator_cpu_s is not None:
            before, after = before | {"load_generator": 0.0}, after | {"load_generator": generator_cpu_s}
        sources = sources_used(self.sources, embedding_sources(self.opts.url, self.opts.api_key))
        return level_report(result, self.load, timings, cpu_used(before, after, result.completed), sources)


def _peer_level(opts: LoadOptions, path: str, peer: tuple[Path, Path], clients: int,
                offset: int) -> tuple[dict[str, Any], int]:
    """One level by the Go generator: its report (its own CPU as the load generator's) and how many it sent."""
    from bench import load_go

    around = _Around(opts)
    result, go_cpu_s = load_go.run_level(
        peer[0], opts.url, path, peer[1], clients=clients, seconds=opts.seconds, offset=offset,
        max_requests=opts.max_requests, timeout_s=opts.timeout_s, api_key=opts.api_key,
        honour_retry_after=opts.honour_retry_after)
    return around.report(result, generator_cpu_s=go_cpu_s), result.completed + result.errors


def run_load(opts: LoadOptions) -> dict[str, Any]:
    """One report per client count, with what was sent and to whom."""
    mix = opts.mix or detect_mix(opts.url, opts.api_key)
    started = time.time()
    if opts.seed is None:  # a run after another against the same service must not find its texts cached
        opts = dataclasses.replace(opts, seed=random.SystemRandom().randrange(2**31))
    bodies = request_bodies(opts, mix)
    with tempfile.TemporaryDirectory(prefix="eventkg-load-") as tmp:
        peer = None
        if opts.peer == "go":
            from bench import load_go

            peer = (load_go.loadgen_binary(), load_go.write_bodies(bodies, Path(tmp) / "bodies.jsonl"))
        levels, peer_levels = asyncio.run(_run(opts, mix, bodies, peer))
    out = {"url": opts.url, "endpoint": f"POST {MIXES[mix]}", "mix": mix, "distinct_requests": len(bodies),
           "seed": opts.seed, "honour_retry_after": opts.honour_retry_after,
           "split": opts.split, "started_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started)),
           "cpu_count": os.cpu_count(), "levels": levels}
    if opts.peer:
        out["peer"], out["peer_levels"] = opts.peer, peer_levels
    if len(levels) == 1:  # one client count: its keys at the top too (requests, errors, qps, ...)
        out.update(levels[0])
    return out


def _by_generator(result: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """(generator, level) in the order run: with a peer, each level by this generator, then by the peer."""
    if not result.get("peer_levels"):
        return [("python", level) for level in result["levels"]]
    return [pair for ours, theirs in zip(result["levels"], result["peer_levels"], strict=True)
            for pair in (("python", ours), (result["peer"], theirs))]


def format_table(result: dict[str, Any]) -> str:
    rows = _by_generator(result)
    lines = [f"{result['endpoint']} at {result['url']} ({result['mix']}, {result['distinct_requests']:,} distinct "
             "requests)", "",
             "| generator | clients | requests | errors | q/s (2xx) | p50 ms | p99 ms | max ms | codes "
             "| load avg (1 min) before/after |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for generator, level in rows:
        lat = level["latency_ms"]
        codes = ", ".join(f"{code}: {n:,}" for code, n in level["codes"].items())
        load = level["load_average"]
        lines.append(f"| {generator} | {level['clients']} | {level['requests']:,} | {level['errors']:,} | "
                     f"{level['qps']} | {lat.get('p50', '-')} | {lat.get('p99', '-')} | {lat.get('max', '-')} | "
                     f"{codes} | {load['before'][0]} / {load['after'][0]} |")
    if any(level.get("cpu_s") for _, level in rows):
        lines += ["", "CPU per level (seconds, and milliseconds per 2xx answer):", "",
                  "| generator | clients | process | CPU s | CPU ms per answer |", "|---|---|---|---|---|"]
        lines += [f"| {generator} | {level['clients']} | {name} | {seconds} | "
                  f"{level['cpu_ms_per_answer'].get(name, '-')} |"
                  for generator, level in rows for name, seconds in level.get("cpu_s", {}).items()]
    if any(level.get("embedding_texts") for _, level in rows):
        lines += ["", "Query texts by where their vector came from (kg_api's /metrics; `cache`: not novel to it):", "",
                  "| generator | clients | texts by source |", "|---|---|---|"]
        lines += [f"| {generator} | {level['clients']} | "
                  + ", ".join(f"{source}: {n:,}" for source, n in level.get("embedding_texts", {}).items()) + " |"
                  for generator, level in rows]
    for level in result["levels"]:
        if level.get("stages_ms"):
            lines += ["", f"stages at {level['clients']} clients (Server-Timing), ms:", "",
                      "| stage | p50 | p90 | p99 | mean |", "|---|---|---|---|---|"]
            lines += [f"| {name} | {s['p50']} | {s['p90']} | {s['p99']} | {s['mean']} |"
                      for name, s in level["stages_ms"].items()]
    return "\n".join(lines)
