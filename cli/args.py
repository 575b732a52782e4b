"""Argument types and argument groups that several commands share."""

from __future__ import annotations

import argparse

from kg_schema.graph import Dataset

LOG_LEVELS = ["critical", "error", "warning", "info", "debug"]


def datasets(value: str) -> list[Dataset]:
    """A comma list of dataset names (`alfred,r2r`)."""
    try:
        out = [Dataset(v.strip().lower()) for v in value.split(",") if v.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"datasets are a comma list of {', '.join(d.value for d in Dataset)}: "
                                         f"{value!r}") from exc
    if not out:
        raise argparse.ArgumentTypeError("name at least one dataset")
    return out


def positive_ints(value: str) -> tuple[int, ...]:
    """A comma list of integers >= 1 (concurrency levels)."""
    try:
        levels = tuple(int(part) for part in value.split(",") if part.strip())
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a comma list of integers: {value!r}") from exc
    if not levels or min(levels) < 1:
        raise argparse.ArgumentTypeError("concurrency levels must be >= 1")
    return levels


def setting_assignment(value: str) -> tuple[str, str]:
    """EVENTKG_NAME=value."""
    name, sep, setting = value.partition("=")
    if not sep or not name.startswith("EVENTKG_"):
        raise argparse.ArgumentTypeError(f"expected EVENTKG_NAME=value, got {value!r}")
    return name, setting


def add_serve_args(p: argparse.ArgumentParser, host_setting: str | None, port_default: int,
                   workers: bool = True, openapi: bool = True) -> None:
    """--host/--port (defaults from the service's settings `<host_setting>_HOST` / `_PORT`, or fixed
    ones when it has none), --workers, --log-level, --print-openapi."""
    if host_setting is None:
        p.add_argument("--host", help="interface to bind (default 127.0.0.1)")
        p.add_argument("--port", type=int, help=f"port to bind (default {port_default})")
    else:
        p.add_argument("--host", help=f"interface to bind (default {host_setting}_HOST, 127.0.0.1)")
        p.add_argument("--port", type=int, help=f"port to bind (default {host_setting}_PORT, {port_default})")
    if workers:
        p.add_argument("--workers", type=int, default=1, help="worker processes (each with its own clients)")
    p.add_argument("--log-level", default="info", choices=LOG_LEVELS)
    if workers:
        # Off by default: a log line per request is event-loop work on the serving path (the
        # services count and time every request in /metrics instead).
        p.add_argument("--access-log", action="store_true", help="log every request (uvicorn's access log)")
    if openapi:
        p.add_argument("--print-openapi", action="store_true",
                       help="print the OpenAPI document and exit (regenerates the committed one in docs/)")
