"""`eventkg serve planner`: run the planner service with uvicorn (or print its OpenAPI schema)."""

from __future__ import annotations

import argparse
import json
import sys


def _run(args: argparse.Namespace) -> int:
    from services.planner.settings import get_settings

    settings = get_settings()
    if args.print_openapi:
        from services.planner.app import create_app

        app = create_app(settings.model_copy(update={"plan_model": False}))
        sys.stdout.write(json.dumps(app.openapi(), indent=2, ensure_ascii=False) + "\n")
        return 0
    import uvicorn

    uvicorn.run("services.planner.app:create_app", factory=True, host=args.host or settings.planner_host,
                port=args.port or settings.planner_port, workers=args.workers, log_level=args.log_level)
    return 0


def register_planner(serve_sub: argparse._SubParsersAction) -> None:
    p = serve_sub.add_parser("planner", help="the planner: /v1/plan/next and /v1/plan/replan (FastAPI)")
    p.add_argument("--host", help="interface to bind (default EVENTKG_PLANNER_HOST, 127.0.0.1)")
    p.add_argument("--port", type=int, help="port to bind (default EVENTKG_PLANNER_PORT, 8300)")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.add_argument("--print-openapi", action="store_true", help="print the OpenAPI schema and exit")
    p.set_defaults(handler=_run)


register = register_planner  # services/serve_cli.py calls each service module's `register`
