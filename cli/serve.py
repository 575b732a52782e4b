"""`eventkg serve kg-api|planner|llm`: the HTTP services, in the foreground."""

from __future__ import annotations

import argparse
import subprocess
import sys

from cli.args import add_serve_args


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
                proxy_headers=True)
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
                port=args.port or settings.planner_port, workers=args.workers, log_level=args.log_level)
    return 0


def _llm(args: argparse.Namespace) -> int:
    from services.local_llm import LOCAL_LLM_HOST, LOCAL_LLM_PORT, MODEL_ALIAS, server_command

    host, port = args.host or LOCAL_LLM_HOST, args.port or LOCAL_LLM_PORT
    print(f"local LLM {MODEL_ALIAS} at http://{host}:{port}/v1 (OpenAI-compatible)", flush=True)
    return subprocess.call(server_command(host, port))


def register(sub: argparse._SubParsersAction) -> None:
    from services.local_llm import LOCAL_LLM_PORT

    p = sub.add_parser("serve", help="run an HTTP service (kg-api, planner, llm)")
    serve = p.add_subparsers(dest="service", required=True, metavar="SERVICE")
    kg = serve.add_parser("kg-api", help="the knowledge service: /v1/retrieve and friends (FastAPI)")
    add_serve_args(kg, "EVENTKG_KG_API", 8100)
    kg.set_defaults(handler=_kg_api)
    planner = serve.add_parser("planner", help="the planner: /v1/plan/next and /v1/plan/replan (FastAPI)")
    add_serve_args(planner, "EVENTKG_PLANNER", 8300)
    planner.set_defaults(handler=_planner)
    llm = serve.add_parser("llm", help="the offline SmolLM2-135M chat server (OpenAI-compatible)")
    add_serve_args(llm, "the local LLM's", LOCAL_LLM_PORT, workers=False, openapi=False)
    llm.set_defaults(handler=_llm)
