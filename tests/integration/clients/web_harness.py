"""Helpers of the web page's browser tests: the web app served over live services, a TCP port in front
of a service that can be switched off and on (a knowledge service that goes away and comes back),
Debian's Chromium driven by Playwright, and files of real `eval nav` and `eval plan` output."""

from __future__ import annotations

import contextlib
import json
import shutil
import socket
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest

from bench.harness import serve_app_in_thread
from evaluation.nav import NavEvalOptions, run_nav_evaluation
from services.neo4j_local.server import free_port
from services.webapp.app import create_app
from services.webapp.settings import WebSettings
from tests.conftest import DATA_DIR
from tests.integration.clients.clients_harness import API_KEY

CHROMIUM = Path("/usr/bin/chromium")
# Without the background-networking flags Chromium keeps calling out, and this machine's closed
# network refuses each call (docs/web.md).
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def web_settings(kg_url: str, planner_url: str, **overrides: Any) -> WebSettings:
    values: dict[str, Any] = {"kg_api_url": kg_url, "kg_api_key": API_KEY, "planner_url": planner_url,
                              "data_dir": DATA_DIR, "web_status_poll_s": 1.0, **overrides}
    return WebSettings(_env_file=None, **values)  # type: ignore[call-arg]


def serve_web(kg_url: str, planner_url: str, **overrides: Any) -> contextlib.AbstractContextManager[str]:
    return serve_app_in_thread(create_app(web_settings(kg_url, planner_url, **overrides)), timeout_s=60, what="web")


class SwitchableProxy:
    """127.0.0.1:`port` forwards to a service while on; while off nothing listens there (connections
    are refused) and the connections it carried are cut."""

    def __init__(self, target_url: str) -> None:
        parts = urlsplit(target_url)
        self.target = (parts.hostname or "127.0.0.1", parts.port or 80)
        self.port = free_port()
        self._listener: socket.socket | None = None
        self._open: set[socket.socket] = set()
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def on(self) -> None:
        listener = socket.socket()
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind(("127.0.0.1", self.port))
        listener.listen(16)
        self._listener = listener
        threading.Thread(target=self._accept, args=(listener,), daemon=True).start()

    def off(self) -> None:
        listener, self._listener = self._listener, None
        if listener is not None:
            listener.close()
        with self._lock:
            for conn in list(self._open):
                with contextlib.suppress(OSError):
                    conn.shutdown(socket.SHUT_RDWR)
                conn.close()
            self._open.clear()

    def _accept(self, listener: socket.socket) -> None:
        while True:
            try:
                client, _ = listener.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(self.target, timeout=10)
            except OSError:
                client.close()
                continue
            with self._lock:
                self._open.update((client, upstream))
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, source: socket.socket, sink: socket.socket) -> None:
        try:
            while chunk := source.recv(65536):
                sink.sendall(chunk)
        except OSError:
            pass
        finally:
            for conn in (source, sink):
                with contextlib.suppress(OSError):
                    conn.shutdown(socket.SHUT_RDWR)


@contextlib.contextmanager
def chromium() -> Iterator[Any]:
    """A headless Debian Chromium under Playwright, with a fresh profile (Playwright's own per launch)."""
    if not CHROMIUM.exists():
        pytest.fail(f"no {CHROMIUM}: run scripts/setup.sh (it installs Debian's chromium and chromium-driver)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS, headless=True)
        try:
            yield browser
        finally:
            browser.close()


@contextlib.contextmanager
def page_of(browser: Any, url: str) -> Iterator[Any]:
    """A page of its own context; errors the page's scripts throw fail the test."""
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.set_default_timeout(60_000)
    try:
        page.goto(url)
        yield page
        assert errors == [], errors
    finally:
        context.close()


def nav_run(folder: Path, limit: int = 12) -> tuple[Path, Path]:
    """(episodes file, trajectories file) of a real `eval nav` run on R2R val_seen: the heuristic
    model with backtracking, over the real navigation graphs."""
    episodes, trajectories = folder / "episodes.json", folder / "trajectories.json"
    run_nav_evaluation(NavEvalOptions(data_dir=DATA_DIR, dataset="r2r", split="val_seen", model="heuristic",
                                      backtrack=True, limit=limit, progress=False, baselines=False),
                       trajectories=trajectories, episodes_file=episodes)
    return episodes, trajectories


def repeated(records: list[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """`n` episode records made of the real ones, each with an instr_id of its own."""
    return [{**records[i % len(records)], "instr_id": f"{records[i % len(records)]['instr_id']}-{i}"} for i in range(n)]


def write_json(path: Path, value: Any) -> Path:
    path.write_text(json.dumps(value))
    return path


def save_screenshot(page: Any, folder: Path | None, name: str) -> None:
    """Into `folder` (EVENTKG_WEB_SCREENSHOTS: docs/img regenerates the docs' pictures), when given."""
    if folder is not None:
        folder.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(folder / name), full_page=True)


def node_available() -> bool:
    return shutil.which("node") is not None and shutil.which("npm") is not None
