"""`eventkg`: the parser of every command (one module each in this package) and the error exit codes."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# Before anything imports torch: libgomp (torch's OpenMP) lets a waiting thread spin through its time
# slice. On 2 cores shared with Neo4j and other jobs the spinning threads kept the working ones off
# the cores: ingest's embedding ran 3-4x slower beside one busy process (docs/benchmarks.md, "OpenMP
# waiting"). An explicit OMP_WAIT_POLICY in the environment wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from kg_schema.errors import EventKGError

# One module per top-level command, each exposing `register(subparsers)`, in `eventkg --help` order.
_COMMANDS = ["neo4j", "migrate", "ingest", "kg", "serve", "eval", "train", "bench"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="eventkg", description="VLN-EventKG: build, serve and evaluate")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in _COMMANDS:
        importlib.import_module(f"cli.{name}").register(sub)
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
