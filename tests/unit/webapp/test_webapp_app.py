"""The web app's routes with kg_api and the planner behind scripted transports: what it forwards, how
their answers and outages reach the page (the envelope, 503 `kg_api_unavailable`), the status the
banner reads, a whole plan step by step, the files and scans routes, and the page itself."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from evaluation.nav import NavEvalOptions, run_nav_evaluation
from kg_schema.paths import PROJECT_ROOT
from services.kg_api.client import AsyncKgApiClient
from services.planner.client import AsyncPlannerClient
from services.webapp import app as app_module
from services.webapp.app import FAST, create_app
from services.webapp.settings import WebSettings
from tests.unit.agent.nav_world import SCAN, write_world

Handler = Callable[[httpx.Request], httpx.Response]
HIT = {"event": {"uid": "alfred:e:1", "text": "pick up the apple", "dataset": "alfred"}, "score": 0.97,
       "successors": [{"event": {"uid": "alfred:e:2", "text": "go to the fridge", "dataset": "alfred"}, "count": 4,
                       "probability": 0.8}]}
READY = {"status": "ready", "checks": {"neo4j": "ok"}}


def answer(subtask: dict | None) -> dict:
    return {"subtask": subtask, "done": subtask is None, "candidates": [], "policy": "kg", "mode": "planS",
            "latency_ms": 1.0, "grounding": {"task_type": "pick_and_place_simple"}}


def refused(request: httpx.Request) -> httpx.Response:
    raise httpx.ConnectError("refused", request=request)


class Services:
    """The scripted kg_api and planner the app talks to, and the requests each received."""

    def __init__(self) -> None:
        self.kg: Handler = lambda r: httpx.Response(200, json=READY if r.url.path == "/readyz" else {"hits": [HIT]})
        self.planner: Handler = lambda r: httpx.Response(200, json=READY)
        self.seen: list[httpx.Request] = []

    def transport(self, which: str) -> httpx.MockTransport:
        def handle(request: httpx.Request) -> httpx.Response:
            self.seen.append(request)
            return (self.kg if which == "kg" else self.planner)(request)
        return httpx.MockTransport(handle)


@pytest.fixture
def data(tmp_path: Path) -> Path:
    return write_world(tmp_path / "data")


@pytest.fixture
def services() -> Services:
    return Services()


def settings(data: Path, **overrides: object) -> WebSettings:
    return WebSettings(_env_file=None, data_dir=data, kg_api_url="http://kg.test",  # type: ignore[call-arg]
                       planner_url="http://planner.test", **overrides)


@pytest.fixture
def client(data: Path, services: Services) -> Iterator[TestClient]:
    with TestClient(create_app(settings(data))) as http:
        state = http.app.state  # type: ignore[attr-defined]
        state.kg = AsyncKgApiClient("http://kg.test", transport=services.transport("kg"), retry=FAST)
        state.planner = AsyncPlannerClient("http://planner.test", transport=services.transport("planner"), retry=FAST)
        yield http


def test_retrieve_is_kg_apis_answer_for_the_same_query(client: TestClient, services: Services) -> None:
    r = client.post("/v1/retrieve", json={"text": "pick up the apple", "k": 3, "mode": "separate", "dataset": "alfred"})
    assert r.status_code == 200 and r.json()["hits"][0]["successors"][0]["count"] == 4
    sent = json.loads(services.seen[-1].read())
    assert services.seen[-1].url.path == "/v1/retrieve"
    assert sent == {"text": "pick up the apple", "k": 3, "mode": "separate", "successors": 5, "dataset": "alfred"}


def test_a_bad_query_is_a_422_naming_the_field_and_never_reaches_kg_api(client: TestClient,
                                                                         services: Services) -> None:
    r = client.post("/v1/retrieve", json={"text": "x", "k": 500})
    assert r.status_code == 422 and r.json()["error"]["code"] == "bad_input"
    assert [f["loc"] for f in r.json()["error"]["fields"]] == [["body", "k"]]
    assert services.seen == []


def test_an_unreachable_kg_api_is_knowledge_service_unavailable(client: TestClient, services: Services) -> None:
    services.kg = refused
    r = client.post("/v1/retrieve", json={"text": "pick up the apple"})
    assert r.status_code == 503 and r.headers["Retry-After"] == "5"
    assert r.json()["error"]["code"] == "kg_api_unavailable"
    assert r.json()["error"]["message"].startswith("knowledge service unavailable: kg_api at http://kg.test")
    status = client.get("/v1/status").json()
    assert status["kg_api"]["ok"] is False and status["kg_api"]["status"] == "unavailable"
    assert status["planner"]["ok"] is True and status["poll_s"] == 3.0
    ready = client.get("/readyz")
    assert ready.status_code == 503 and ready.json()["checks"]["planner"] == "ok"


def test_kg_apis_own_refusal_reaches_the_page_with_its_fields(client: TestClient, services: Services) -> None:
    body = {"error": {"code": "bad_input", "message": "text: too long",
                      "fields": [{"loc": ["body", "text"], "msg": "at most 1000 characters"}]}}
    services.kg = lambda r: httpx.Response(422, json=body)
    r = client.post("/v1/retrieve", json={"text": "pick up the apple"})
    assert r.status_code == 422 and r.json()["error"]["fields"] == body["error"]["fields"]
    services.kg = lambda r: httpx.Response(404, json={"error": {"code": "not_found", "message": "no concept x"}})
    assert client.get("/v1/concepts/x/next", params={"dataset": "alfred"}).status_code == 404
    services.kg = lambda r: httpx.Response(500, text="boom")
    failed = client.get("/v1/events/alfred:e:1")
    assert failed.status_code == 502 and failed.json()["error"]["code"] == "kg_api_error"


def test_a_plan_is_asked_step_by_step_with_the_history_until_done(client: TestClient, services: Services) -> None:
    steps = [{"text": "go to the counter", "action": "GotoLocation", "args": ["countertop"]},
             {"text": "pick up the apple", "action": "PickupObject", "args": ["apple"]}, None]
    services.planner = lambda r: httpx.Response(200, json=answer(steps[len(json.loads(r.read())["history"])]))
    r = client.post("/v1/plan", json={"task": "put an apple in the fridge", "mode": "planS"})
    assert r.status_code == 200
    plan = r.json()
    assert [s["subtask"] for s in plan["steps"]] == steps and plan["done"] is True
    assert plan["grounding"] == {"task_type": "pick_and_place_simple"}
    sent = [json.loads(q.read()) for q in services.seen]
    assert [len(b["history"]) for b in sent] == [0, 1, 2] and sent[0]["mode"] == "planS" and "policy" not in sent[0]


def test_a_plan_stops_at_its_step_limit(client: TestClient, services: Services) -> None:
    services.planner = lambda r: httpx.Response(200, json=answer({"text": "turn left"}))
    plan = client.post("/v1/plan", json={"task": "walk", "dataset": "r2r", "max_steps": 3}).json()
    assert len(plan["steps"]) == 3 and plan["done"] is False


def test_a_planner_outage_and_its_knowledge_services_are_told_apart(client: TestClient, services: Services) -> None:
    services.planner = refused
    r = client.post("/v1/plan", json={"task": "walk"})
    assert r.status_code == 503 and r.json()["error"]["code"] == "planner_unavailable"
    down = {"error": {"code": "kg_api_unavailable", "message": "the knowledge service is unavailable"}}
    services.planner = lambda r: httpx.Response(503, json=down)
    assert client.post("/v1/plan", json={"task": "walk"}).json()["error"]["code"] == "kg_api_unavailable"


def test_files_and_scans(client: TestClient, data: Path, tmp_path: Path) -> None:
    bad = client.post("/v1/files", params={"name": "t.json", "dataset": "r2r", "split": "val_seen"},
                      content=b'[{"instr_id": "1_0", "trajectory": [["x"]]}]')
    assert bad.status_code == 422 and bad.json()["error"]["code"] == "bad_file"
    assert bad.json()["error"]["message"].startswith("t.json: record 1 (instr_id 1_0): trajectory.0: viewpoint x")
    blank = client.post("/v1/files", params={"name": " "}, content=b"[]")
    assert blank.status_code == 422 and blank.json()["error"]["fields"][0]["loc"] == ["query", "name"]
    latin = client.post("/v1/files", params={"name": "l.json"}, content="[\"café\"]".encode("latin-1"))
    assert latin.json()["error"]["message"] == "l.json: not UTF-8 text (byte 5)"
    # An episodes file, sent back whole or only checked.
    episodes = tmp_path / "episodes.json"
    run_nav_evaluation(NavEvalOptions(data_dir=data, dataset="r2r", split="val_seen", progress=False, baselines=False),
                       episodes_file=episodes)
    whole = client.post("/v1/files", params={"name": "e.json"}, content=episodes.read_bytes()).json()
    assert whole["kind"] == "episodes" and len(whole["episodes"]) == 2 and whole["scans"] == [SCAN]
    checked = client.post("/v1/files", params={"name": "e.json", "records": "false"},
                          content=episodes.read_bytes()).json()
    assert checked["episodes"] is None and checked["kind"] == "episodes" and checked["scans"] == [SCAN]
    scan = client.get(f"/v1/scans/{SCAN}")
    assert scan.status_code == 200 and len(scan.json()["viewpoints"]) == 7 and scan.json()["floors"][0]["index"] == 0
    assert client.get("/v1/scans/noSuchScan").status_code == 404
    assert client.get("/v1/scans/..%2Fetc").status_code in (404, 422)


def test_a_file_over_the_size_limit_is_refused(data: Path) -> None:
    with TestClient(create_app(settings(data, web_max_file_mb=0.001))) as http:
        r = http.post("/v1/files", params={"name": "big.json"}, content=("[" + "0," * 1000 + "0]").encode())
    assert r.status_code == 422 and r.json()["error"]["code"] == "bad_file"
    assert r.json()["error"]["message"] == ("big.json: the file is 0.0 MB, more than EVENTKG_WEB_MAX_FILE_MB (0.001) "
                                            "allows")


def test_the_page_and_its_scripts_are_served(data: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    front = tmp_path / "frontend"
    (front / "public").mkdir(parents=True)
    (front / "dist").mkdir()
    (front / "public" / "index.html").write_text("<title>VLN-EventKG</title>")
    (front / "dist" / "main.js").write_text("export {};")
    monkeypatch.setattr(app_module, "FRONTEND", front)
    with TestClient(create_app(settings(data))) as http:
        assert http.get("/").text == "<title>VLN-EventKG</title>"
        js = http.get("/static/js/main.js")
        assert js.status_code == 200 and "javascript" in js.headers["content-type"]
    (front / "dist" / "main.js").unlink()
    with TestClient(create_app(settings(data))) as http:
        page = http.get("/")
        assert page.status_code == 503 and "scripts/setup.sh" in page.text


def test_the_web_app_has_no_neo4j_of_its_own() -> None:
    code = ("import sys, services.webapp.app; print(sorted(m for m in sys.modules "
            "if m.split('.')[0] == 'neo4j' or m.startswith(('kg_schema.db', 'services.ingest'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=PROJECT_ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
