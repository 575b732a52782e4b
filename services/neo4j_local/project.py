"""The project's own local Neo4j: its home under `.neo4j/`, its jars, its generated password in `.env`."""

from __future__ import annotations

import secrets
from pathlib import Path

from kg_schema.paths import LOCAL_ENV_FILE, PROJECT_ROOT
from kg_schema.settings import LocalNeo4jConfig
from services.neo4j_local.envfile import read_env, update_env
from services.neo4j_local.server import LocalNeo4j, install_jars


def local_server(cfg: LocalNeo4jConfig | None = None) -> LocalNeo4j:
    cfg = cfg or LocalNeo4jConfig()
    home = Path(cfg.neo4j_home) if cfg.neo4j_home else PROJECT_ROOT / ".neo4j"
    return LocalNeo4j(home=home, lib_dir=home / "lib", bolt_port=cfg.neo4j_bolt_port,
                      http_port=cfg.neo4j_http_port, heap=cfg.neo4j_heap, pagecache=cfg.neo4j_pagecache)


def install(cfg: LocalNeo4jConfig) -> None:
    """Jars from Maven Central (nothing when present), then the URI, user and a generated password in `.env`."""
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
