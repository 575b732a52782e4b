"""`eventkg serve mcp`: the MCP tool server over stdio (default) or streamable HTTP."""

from __future__ import annotations

import argparse
import os


def _run(args: argparse.Namespace) -> int:
    import logging

    from services.mcp_server.server import build_server

    # One INFO line per HTTP call would drown the host's log of this server.
    logging.getLogger("httpx").setLevel(logging.WARNING)
    api_key = os.environ.get("EVENTKG_API_KEY") or None
    server = build_server(args.kg_url, args.planner_url, api_key=api_key)
    if args.transport == "stdio":
        server.run("stdio")
    else:
        server.run("streamable-http", host=args.host, port=args.port)
    return 0


def register_mcp(serve_sub: argparse._SubParsersAction) -> None:
    p = serve_sub.add_parser("mcp", help="MCP tool server: the knowledge service and planner as LLM tools")
    p.add_argument("--transport", choices=["stdio", "streamable-http"], default="stdio",
                   help="stdio (default: an MCP host launches this command) or streamable-http")
    p.add_argument("--kg-url", default=os.environ.get("EVENTKG_KG_API_URL", "http://127.0.0.1:8100"),
                   help="kg_api base URL (default EVENTKG_KG_API_URL or http://127.0.0.1:8100); "
                        "its API key is read from EVENTKG_API_KEY")
    p.add_argument("--planner-url", default=os.environ.get("EVENTKG_PLANNER_URL", "http://127.0.0.1:8300"),
                   help="planner base URL (default EVENTKG_PLANNER_URL or http://127.0.0.1:8300)")
    p.add_argument("--host", default="127.0.0.1", help="streamable-http: interface to bind")
    p.add_argument("--port", type=int, default=8400, help="streamable-http: port to bind (default 8400; path /mcp)")
    p.set_defaults(handler=_run)


register = register_mcp  # services/serve_cli.py calls each service module's `register`
