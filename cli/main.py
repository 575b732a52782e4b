"""`eventkg`: the parser of every command (one module each in this package) and the error exit codes."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from pydantic import ValidationError

from kg_schema.errors import EventKGError


def openmp_wait_policy(environ: dict[str, str] | os._Environ[str], load_1min: float, cpus: int) -> str | None:
    """OMP_WAIT_POLICY for this run: PASSIVE when the machine is already busy, else libgomp's default.

    libgomp (torch's OpenMP) lets a waiting thread spin through its time slice. Beside one busy process
    on 2 cores the spinning kept the working thread off its core: ingest's embedding ran 125-145
    texts/s against 285-327 with passive waiting; idle, passive cost a quarter (361-372 against
    457-513; docs/benchmarks.md, "OpenMP waiting"). An explicit setting wins."""
    if "OMP_WAIT_POLICY" in environ or load_1min < cpus:
        return None
    return "PASSIVE"


# Here, before anything imports torch: libgomp reads the variable once, when torch loads it.
if (_policy := openmp_wait_policy(os.environ, os.getloadavg()[0], os.cpu_count() or 1)) is not None:
    os.environ["OMP_WAIT_POLICY"] = _policy

# One module per top-level command, each exposing `register(subparsers)`, in `eventkg --help` order.
_COMMANDS = ["neo4j", "migrate", "ingest", "kg", "serve", "eval", "train", "bench", "report"]


def settings_problem(exc: ValidationError) -> str:
    """One line per invalid value, named as the environment variable (or .env line) that sets it."""
    prefix = "EVENTKG_"
    problems = [f"{prefix}{'_'.join(str(p) for p in e['loc']).upper()}={e.get('input')!r}: {e['msg']}"
                for e in exc.errors()]
    return f"invalid setting{'s' if len(problems) > 1 else ''} ({exc.title}, from the environment or .env): " \
        + "; ".join(problems)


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
    except ValidationError as exc:   # a setting from the environment or .env (pydantic-settings)
        print(f"eventkg: error: {settings_problem(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:          # `eventkg ... --json | head`: the reader left; say nothing more
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print("eventkg: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
