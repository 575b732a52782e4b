"""`eventkg serve kg-api|planner|web|llm|mcp|fold-graphs`: the services, in the foreground."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

from cli.args import add_serve_args, datasets
from kg_schema.paths import DEFAULT_DATA_DIR


def _kg_api(args: argparse.Namespace) -> int:
    from services.kg_api.settings import get_settings

    settings = get_settings()
    if args.print_openapi:
        from services.kg_api.app import create_app
        from services.web.openapi import openapi_json

        sys.stdout.write(openapi_json(create_app(settings)))
        return 0
    import uvicorn

    # A factory, so each worker process builds its own app and its own driver.
    uvicorn.run("services.kg_api.app:create_app", factory=True, host=args.host or settings.kg_api_host,
                port=args.port or settings.kg_api_port, workers=args.workers, log_level=args.log_level,
                proxy_headers=True, access_log=args.access_log)
    return 0


def _planner(args: argparse.Namespace) -> int:
    from services.planner.settings import get_settings

    settings = get_settings()
    if args.print_openapi:
        from services.planner.app import create_app
        from services.web.openapi import openapi_json

        sys.stdout.write(openapi_json(create_app(settings.model_copy(update={"plan_model": False}))))
        return 0
    import uvicorn

    uvicorn.run("services.planner.app:create_app", factory=True, host=args.host or settings.planner_host,
                port=args.port or settings.planner_port, workers=args.workers, log_level=args.log_level,
                access_log=args.access_log)
    return 0


def _web(args: argparse.Namespace) -> int:
    from services.webapp.settings import get_settings

    settings = get_settings()
    if args.print_openapi:
        from services.web.openapi import openapi_json
        from services.webapp.app import create_app

        sys.stdout.write(openapi_json(create_app(settings)))
        return 0
    import uvicorn

    host, port = args.host or settings.web_host, args.port or settings.web_port
    print(f"web page at http://{host}:{port}/ (kg_api {settings.kg_api_url}, planner {settings.planner_url})",
          flush=True)
    uvicorn.run("services.webapp.app:create_app", factory=True, host=host, port=port, log_level=args.log_level,
                access_log=args.access_log)
    return 0


def _llm(args: argparse.Namespace) -> int:
    from services.local_llm import LOCAL_LLM_HOST, LOCAL_LLM_PORT, MODEL_ALIAS, server_command

    host, port = args.host or LOCAL_LLM_HOST, args.port or LOCAL_LLM_PORT
    print(f"local LLM {MODEL_ALIAS} at http://{host}:{port}/v1 (OpenAI-compatible)", flush=True)
    return subprocess.call(server_command(host, port))


def _mcp(args: argparse.Namespace) -> int:
    import logging

    from services.mcp_server.server import build_server

    # One INFO line per HTTP call would drown the host's log of this server.
    logging.getLogger("httpx").setLevel(logging.WARNING)
    server = build_server(args.kg_url, args.planner_url, api_key=os.environ.get("EVENTKG_API_KEY") or None)
    if args.transport == "stdio":
        server.run("stdio")
    else:
        server.run("streamable-http", host=args.host, port=args.port)
    return 0


def _fold_graphs(args: argparse.Namespace) -> int:
    """Build (once) and serve the two train-fit fold graphs, each by its own kg_api, until interrupted."""
    import signal
    import time

    from kg_schema.errors import BadInput
    from kg_schema.settings import EmbeddingConfig
    from kg_schema.splits import TRAIN_FIT_FOLDS
    from services.ingest.fold_graphs import build_fold, fold_graph

    ports = [int(p) for p in args.ports.split(",") if p.strip()]
    if len(ports) != len(TRAIN_FIT_FOLDS):
        raise BadInput(f"--ports takes {len(TRAIN_FIT_FOLDS)} ports, one per fold, got {args.ports!r}")
    if not args.data.is_dir():
        raise BadInput(f"data directory not found: {args.data}")
    graphs = []
    services: list[subprocess.Popen[bytes]] = []
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))   # a `kill` stops the servers too
    try:
        for fold in TRAIN_FIT_FOLDS:
            # Opened once the one before listens, so that its free ports are not given out twice.
            graph = fold_graph(args.root, fold, args.heap, args.pagecache)
            graphs.append(graph)
            report = build_fold(graph, args.data, args.datasets, EmbeddingConfig(), limit=args.limit,
                                progress=not args.quiet)
            built = "built" if report is not None else "already built"
            print(f"{graph.fold}: {built}, Neo4j at {graph.server.bolt_uri} (home {graph.server.home})", flush=True)
        for graph, port in zip(graphs, ports, strict=True):
            argv = [sys.executable, "-m", "cli", "serve", "kg-api", "--host", "127.0.0.1", "--port", str(port),
                    "--log-level", args.log_level]
            services.append(subprocess.Popen(argv, env={**os.environ, **graph.env()}))
        urls = ",".join(f"http://127.0.0.1:{p}" for p in ports)
        print(f"serving the fold graphs: eventkg train action-model --split train-fit --graph-features {urls}",
              flush=True)
        while all(s.poll() is None for s in services):
            time.sleep(1.0)
        return 1    # a kg_api exited on its own (its log says why)
    except KeyboardInterrupt:
        return 0
    finally:
        for service in services:
            service.terminate()
        for service in services:
            service.wait(timeout=30)
        for graph in graphs:
            graph.server.stop()


def register(sub: argparse._SubParsersAction) -> None:
    from services.local_llm import LOCAL_LLM_PORT

    p = sub.add_parser("serve", help="run a service (kg-api, planner, web, llm, mcp)")
    serve = p.add_subparsers(dest="service", required=True, metavar="SERVICE")
    kg = serve.add_parser("kg-api", help="the knowledge service: /v1/retrieve and friends (FastAPI)")
    add_serve_args(kg, "EVENTKG_KG_API", 8100)
    kg.set_defaults(handler=_kg_api)
    planner = serve.add_parser("planner", help="the planner: /v1/plan/next and /v1/plan/replan (FastAPI)")
    add_serve_args(planner, "EVENTKG_PLANNER", 8300)
    planner.set_defaults(handler=_planner)
    web = serve.add_parser("web", help="the web page over kg-api and the planner, and eval's episodes files")
    add_serve_args(web, "EVENTKG_WEB", 8500, workers=False)
    web.add_argument("--access-log", action="store_true", help="log every request (uvicorn's access log)")
    web.set_defaults(handler=_web)
    llm = serve.add_parser("llm", help="the offline SmolLM2-135M chat server (OpenAI-compatible)")
    add_serve_args(llm, None, LOCAL_LLM_PORT, workers=False, openapi=False)
    llm.set_defaults(handler=_llm)
    mcp = serve.add_parser("mcp", help="MCP tool server: the knowledge service and planner as LLM tools")
    mcp.add_argument("--transport", choices=["stdio", "streamable-http"], default="stdio",
                     help="stdio (default: an MCP host launches this command) or streamable-http")
    mcp.add_argument("--kg-url", default=os.environ.get("EVENTKG_KG_API_URL", "http://127.0.0.1:8100"),
                     help="kg_api base URL (default EVENTKG_KG_API_URL or http://127.0.0.1:8100); "
                          "its API key is read from EVENTKG_API_KEY")
    mcp.add_argument("--planner-url", default=os.environ.get("EVENTKG_PLANNER_URL", "http://127.0.0.1:8300"),
                     help="planner base URL (default EVENTKG_PLANNER_URL or http://127.0.0.1:8300)")
    mcp.add_argument("--host", default="127.0.0.1", help="streamable-http: interface to bind")
    mcp.add_argument("--port", type=int, default=8400, help="streamable-http: port to bind (default 8400; path /mcp)")
    mcp.set_defaults(handler=_mcp)
    folds = serve.add_parser("fold-graphs", help="the two train-fit fold graphs (built once) and a kg_api for each: "
                             "what train action-model --graph-features reads")
    folds.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help="folder holding r2r/, reverie/")
    folds.add_argument("--datasets", type=datasets, default="r2r,reverie", help="comma list (default r2r,reverie)")
    folds.add_argument("--root", type=Path, default=Path("runs/fold-graphs"),
                       help="folder of the two Neo4j homes (default runs/fold-graphs)")
    folds.add_argument("--ports", default="8121,8122", help="kg_api ports of train-fit-a and train-fit-b")
    folds.add_argument("--limit", type=int, help="at most this many records per dataset (tests)")
    folds.add_argument("--heap", default="2g", help="each server's JVM heap (default 2g)")
    folds.add_argument("--pagecache", default="1g", help="each server's page cache (default 1g)")
    folds.add_argument("--log-level", default="warning", help="the kg_api servers' log level")
    folds.add_argument("--quiet", action="store_true", help="no progress bars")
    folds.set_defaults(handler=_fold_graphs)
