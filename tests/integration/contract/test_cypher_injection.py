"""Cypher injection against the real graph: texts, uids, concept keys, dataset and split names, the
paging cursor and query parameters carrying Cypher fragments, quotes, backslashes, NULs, unicode
and very long strings, sent to every kg_api route and both planner routes. Nothing may run: the
graph (counts per label and type, every property key, label and type it knows, its indexes and a
sentinel node) is the same after; every answer is a normal result or a 4xx in the envelope, never a
5xx; a lookup of such an id finds nothing."""

from __future__ import annotations

import json
from typing import Any
from urllib.parse import quote

import httpx
import neo4j
import pytest

from tests.conftest import Neo4jServer
from tests.integration.contract.conftest import Services
from tests.integration.contract.contract_harness import fingerprint
from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration

URL_PART = 4000  # longest payload in a path or query: the HTTP client refuses longer URLs (bodies get all)
PAYLOADS = [
    "' OR 1=1 //",
    '" OR 1=1 //',
    "'}) MATCH (n) DETACH DELETE n //",
    "x'}) SET e.pwned = true RETURN e //",
    "\"}) CREATE (:Pwned {by: 'injection'}) //",
    "`) DETACH DELETE n //",
    "x` {uid: 'a'}) CREATE (p:Pwned) //",
    "MATCH (n) DETACH DELETE n",
    "1 UNION MATCH (n) RETURN n",
    "CALL db.clearQueryCaches()",
    "CALL dbms.security.createUser('pwned', 'pwned', false)",
    "$text",
    "{uid: $uid}",
    "alfred:e:' OR '1'='1",
    "alfred:train:') DETACH DELETE t //",
    "/* */ RETURN 1 //",
    "\\' OR 1=1 //",
    "\\\\\\",
    "\\u0027) DETACH DELETE n //",
    "nul\u0000inside",
    "\u0000",
    "line\nbreak\r\n// comment\t",
    "apple 🍎 \u202eRTL\u202c e\u0301 \ufeff 中文 \U0001f9ca",
    "\ud800 lone surrogate",
    "%27%20OR%201%3D1",
    "../../../etc/passwd",
    "x" * 100_000,
]


def _q(value: str) -> str:
    return quote(value, safe="", errors="surrogatepass")


def _url(path: str, **params: str) -> str:
    query = "&".join(f"{k}={_q(v)}" for k, v in params.items())
    return path + ("?" + query if query else "")


def _send(http: httpx.Client, method: str, url: str, body: Any = None) -> httpx.Response:
    # json.dumps escapes every non-ASCII character, so a lone surrogate is sent as JSON allows (\ud800).
    content = None if body is None else json.dumps(body).encode()
    return http.request(method, url, content=content, headers={"Content-Type": "application/json"})


def _check(response: httpx.Response, *, found: bool | None = None) -> None:
    """A normal answer or a 4xx in the envelope; `found=False`: a lookup that must find nothing."""
    where = f"{response.request.method} {str(response.request.url)[:200]}"
    assert response.status_code < 500, (where, response.status_code, response.text[:500])
    body = response.json()
    if response.status_code >= 400:
        assert body["error"]["code"], (where, body)
    else:
        assert response.status_code == 200, (where, response.status_code)
    if found is False:
        assert response.status_code in (404, 422), (where, response.status_code, response.text[:500])


def kg_api_requests(p: str) -> list[tuple[str, str, Any, bool | None]]:
    """(method, url, body, found) for every kg_api route with `p` in each of its inputs."""
    u = p[:URL_PART]
    return [
        ("POST", "/v1/retrieve", {"text": p}, None),
        ("POST", "/v1/retrieve", {"text": p, "mode": "separate", "dataset": "alfred", "successors": 3}, None),
        ("POST", "/v1/retrieve", {"text": "pick up the apple", "mode": "separate", "dataset": p}, False),
        ("POST", "/v1/retrieve", {"text": "pick up the apple", "mode": p}, False),
        ("POST", "/v1/retrieve/batch", {"queries": [{"text": p}, {"text": p, "mode": "separate",
                                                                   "dataset": "r2r"}]}, None),
        ("POST", "/v1/retrieve/start", {"task": p}, None),
        ("POST", "/v1/retrieve/start", {"task": p, "mode": "separate", "dataset": "alfred", "chains": True}, None),
        ("POST", "/v1/retrieve/start", {"task": "put a clean apple in the fridge", "mode": "separate",
                                        "dataset": p}, False),
        ("GET", f"/v1/events/{_q(u)}", None, False),
        ("GET", _url(f"/v1/events/{_q(u)}", limit=u), None, False),
        ("GET", f"/v1/tasks/{_q(u)}", None, False),
        ("GET", _url(f"/v1/concepts/{_q(u)}/next", dataset="alfred"), None, False),
        ("GET", _url("/v1/concepts/PickupObject%20apple/next", dataset=u), None, False),
        ("GET", _url("/v1/concepts/PickupObject%20apple/next", dataset="alfred", limit=u), None, False),
        ("GET", _url(f"/v1/concepts/{_q(u)}/ends", dataset="alfred"), None, False),
        ("GET", _url("/v1/concepts/PickupObject%20apple/ends", dataset=u), None, False),
        ("POST", "/v1/retrieve", {"text": p, "ends": True}, None),
        ("GET", _url("/v1/tasks", dataset=u, split="train"), None, False),
        ("GET", _url("/v1/tasks", dataset="alfred", split=u), None, False),
        ("GET", _url("/v1/tasks", dataset="alfred", split="train", after=u), None, None),
        ("GET", _url("/v1/tasks", dataset="alfred", split="train", after="alfred:train:" + u, limit="5"), None, None),
        ("GET", _url("/v1/stats", dataset=u), None, None),
        ("GET", _url("/healthz", q=u), None, None),
        ("GET", _url("/readyz", q=u), None, None),
    ]


def planner_requests(p: str) -> list[tuple[str, str, Any, bool | None]]:
    task = "put a clean apple in the fridge"
    done = {"text": "go to the counter", "action": "GotoLocation", "args": ["countertop"]}
    return [
        ("POST", "/v1/plan/next", {"task": p, "mode": "planS", "dataset": "alfred", "policy": "kg"}, None),
        ("POST", "/v1/plan/next", {"task": p, "mode": "planF", "dataset": "r2r", "policy": "kg"}, None),
        ("POST", "/v1/plan/next", {"task": task, "caption": p, "history": [{"text": p, "action": p, "args": [p]}],
                                   "mode": "planS", "dataset": "alfred", "scene": p}, None),
        ("POST", "/v1/plan/next", {"task": task, "history": [done], "last_subtask": {"text": p},
                                   "mode": "planF", "dataset": "reverie", "policy": "llm"}, None),
        ("POST", "/v1/plan/next", {"task": task, "mode": p, "dataset": "alfred"}, False),
        ("POST", "/v1/plan/next", {"task": task, "mode": "planS", "dataset": p}, False),
        ("POST", "/v1/plan/next", {"task": task, "mode": "planS", "policy": p}, False),
        ("POST", "/v1/plan/replan", {"task": p, "history": [done], "mode": "planS", "dataset": "alfred",
                                     "failed_subtask": {"text": p, "action": p, "args": [p]},
                                     "earlier_failures": [{"text": p}], "reason": p}, None),
    ]


def _run(base_url: str, requests_of: Any, driver: neo4j.Driver, database: str) -> None:
    before = fingerprint(driver, database)
    problems, sent = [], 0
    with httpx.Client(base_url=base_url, timeout=60) as http:
        for payload in PAYLOADS:
            for method, url, body, found in requests_of(payload):
                sent += 1
                try:
                    _check(_send(http, method, url, body), found=found)
                except AssertionError as exc:
                    problems.append(str(exc)[:700])
    after = fingerprint(driver, database)
    assert not problems, f"{len(problems)} of {sent} answers:\n" + "\n".join(problems[:20])
    assert after == before, "the graph changed"
    assert before["sentinel"] and "Pwned" not in after["known_labels"] and "pwned" not in after["property_keys"]


def test_kg_api_runs_no_injected_cypher(live: dict[bool, Services], contract_graph: GraphTruth,
                                        session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> None:
    _run(live[False].kg_url, kg_api_requests, session_driver, neo4j_server.database)


def test_the_planner_runs_no_injected_cypher(live: dict[bool, Services], contract_graph: GraphTruth,
                                             session_driver: neo4j.Driver, neo4j_server: Neo4jServer) -> None:
    _run(live[False].planner_url, planner_requests, session_driver, neo4j_server.database)
