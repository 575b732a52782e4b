"""`eventkg neo4j install|start|stop|status`: the local Neo4j, without Docker."""

from __future__ import annotations

import argparse

from kg_schema.settings import LocalNeo4jConfig, Neo4jConfig
from services.neo4j_local.project import install, local_server


def _run(args: argparse.Namespace) -> int:
    cfg = LocalNeo4jConfig()
    server = local_server(cfg)
    if args.neo4j_command == "install":
        install(cfg)
    elif args.neo4j_command == "start":
        password = Neo4jConfig().neo4j_password
        if password is not None:
            server.set_initial_password(password.get_secret_value())
        print(server.start(timeout=cfg.neo4j_start_timeout).describe())
    elif args.neo4j_command == "stop":
        print("neo4j: stopped" if server.stop() else "neo4j: was not running")
    else:
        status = server.status()
        print(status.describe())
        return 0 if status.running else 3
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("neo4j", help="manage the local Neo4j server (no Docker needed)")
    cmds = p.add_subparsers(dest="neo4j_command", required=True)
    cmds.add_parser("install", help="resolve Neo4j from Maven Central, generate the password into .env")
    cmds.add_parser("start", help="start the server; returns once Bolt answers")
    cmds.add_parser("stop", help="stop the server this project started")
    cmds.add_parser("status", help="running or not, and where (exit 3 when not running)")
    p.set_defaults(handler=_run)
