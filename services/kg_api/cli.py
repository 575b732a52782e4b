"""`eventkg serve kg-api`: run the knowledge service with uvicorn (or print its OpenAPI schema)."""

from __future__ import annotations

import argparse
import sys


def _run(args: argparse.Namespace) -> int:
    from services.kg_api.settings import get_settings

    settings = get_settings()
    if args.print_openapi:
        from services.kg_api.app import create_app, openapi_json

        sys.stdout.write(openapi_json(create_app(settings)))
        return 0
    import uvicorn

    # A factory, so each worker process builds its own app and its own driver.
    uvicorn.run("services.kg_api.app:create_app", factory=True, host=args.host or settings.kg_api_host,
                port=args.port or settings.kg_api_port, workers=args.workers, log_level=args.log_level,
                proxy_headers=True)
    return 0


def register(serve_sub: argparse._SubParsersAction) -> None:
    p = serve_sub.add_parser("kg-api", help="the knowledge service: /v1/retrieve and friends (FastAPI)")
    p.add_argument("--host", help="interface to bind (default EVENTKG_KG_API_HOST, 127.0.0.1)")
    p.add_argument("--port", type=int, help="port to bind (default EVENTKG_KG_API_PORT, 8100)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (each with its own driver)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.add_argument("--print-openapi", action="store_true",
                   help="print the OpenAPI schema and exit (regenerate docs/openapi.json with it)")
    p.set_defaults(handler=_run)
