"""`eventkg neo4j install|start|stop|status`."""

from __future__ import annotations

import argparse
import secrets
from pathlib import Path

from kg_schema.paths import LOCAL_ENV_FILE, PROJECT_ROOT
from kg_schema.settings import LocalNeo4jConfig, Neo4jConfig
from services.neo4j_local.envfile import read_env, update_env
from services.neo4j_local.server import LocalNeo4j, install_jars


def local_server(cfg: LocalNeo4jConfig | None = None) -> LocalNeo4j:
    cfg = cfg or LocalNeo4jConfig()
    home = Path(cfg.neo4j_home) if cfg.neo4j_home else PROJECT_ROOT / ".neo4j"
    return LocalNeo4j(home=home, lib_dir=home / "lib", bolt_port=cfg.neo4j_bolt_port,
                      http_port=cfg.neo4j_http_port, heap=cfg.neo4j_heap, pagecache=cfg.neo4j_pagecache)


def install(cfg: LocalNeo4jConfig) -> None:
    server = local_server(cfg)
    fetched = install_jars(server.lib_dir, cfg.neo4j_version, cfg.neo4j_browser_version)
    print(f"neo4j {cfg.neo4j_version}: {'installed' if fetched else 'already installed'} in {server.lib_dir}")
    env = read_env(LOCAL_ENV_FILE)
    password = env.get("EVENTKG_NEO4J_PASSWORD") or secrets.token_urlsafe(18)
    update_env(LOCAL_ENV_FILE, {
        "EVENTKG_NEO4J_URI": server.bolt_uri,
        "EVENTKG_NEO4J_USER": "neo4j",
        "EVENTKG_NEO4J_PASSWORD": password,
    })
    if server.set_initial_password(password):
        print(f"neo4j: initial password generated into {LOCAL_ENV_FILE}")
    if server.browser_available():
        print(f"neo4j: Browser will be at http://127.0.0.1:{server.http_port}/browser/")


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
