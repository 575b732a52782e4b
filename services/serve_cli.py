"""`eventkg serve <service>`: the HTTP services. Each service module exposes `register(serve_sub)`."""

from __future__ import annotations

import argparse
import importlib

# Add a service here (e.g. "services.planner.cli") and it appears under `eventkg serve`.
_SERVICES = [
    "services.kg_api.cli",
    "services.planner.cli",
    "services.planner.local_llm",
    "services.mcp_server.cli",
]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run an HTTP service (kg-api, ...)")
    serve_sub = p.add_subparsers(dest="service", required=True, metavar="SERVICE")
    for name in _SERVICES:
        importlib.import_module(name).register(serve_sub)
