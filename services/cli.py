"""The `eventkg` command. Each area registers its own subcommands; heavy imports stay inside handlers."""

from __future__ import annotations

import argparse
import importlib
import sys

from kg_schema.errors import EventKGError

# Modules exposing `register(subparsers)`; listed here so `eventkg --help` shows every area.
_AREAS = [
    "services.neo4j_local.cli",
    "services.schema_cli",
    "services.serve_cli",
    "services.ingest.cli",
    "services.eval_cli",
    "services.bench_cli",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eventkg", description="VLN-EventKG: build, serve and evaluate")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in _AREAS:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except EventKGError as exc:
        print(f"eventkg: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("eventkg: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
