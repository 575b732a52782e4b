"""The web page (`eventkg serve web`) end to end in a real headless Chromium, driven by Playwright,
against the live kg_api and planner over the package's real graph: ask the graph and expand a
successor, a concept's page, a goal's plan, episodes, trajectories and plans files drawn and
counted, 1,000 episodes opened (the time printed), the error states; and Neo4j Browser on the
throw-away server: logged into, a cookbook query run, no product-usage banner.

EVENTKG_WEB_SCREENSHOTS=docs/img writes the docs' screenshots of each view (docs/web.md)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import neo4j
import pytest

from evaluation.plan_errors import episode_row
from kg_schema.paths import PROJECT_ROOT
from services.kg_api.client import KgApiClient
from tests.conftest import TEST_PASSWORD, Neo4jServer
from tests.integration.clients.clients_harness import API_KEY, Live
from tests.integration.clients.test_cypher_cookbook import RECIPES
from tests.integration.clients.web_harness import (
    SwitchableProxy,
    chromium,
    nav_run,
    node_available,
    page_of,
    repeated,
    save_screenshot,
    serve_web,
    write_json,
)
from tests.integration.kg_api.kg_api_harness import GraphTruth

pytestmark = pytest.mark.integration
FRONTEND = PROJECT_ROOT / "services" / "webapp" / "frontend"
SHOTS = Path(os.environ["EVENTKG_WEB_SCREENSHOTS"]) if os.environ.get("EVENTKG_WEB_SCREENSHOTS") else None
BANNER = "we collect information on product usage"


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium() as found:
        yield found


@pytest.fixture(scope="module")
def web_url(live: Live) -> Iterator[str]:
    if not (FRONTEND / "dist" / "main.js").is_file():
        pytest.fail("the page is not built: run scripts/setup.sh (npm ci and tsc in services/webapp/frontend)")
    with serve_web(live.kg_url, live.planner_url) as url:
        yield url


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("web-runs")
    episodes, trajectories = nav_run(folder)
    return {"episodes": episodes, "trajectories": trajectories, "folder": folder}


def kg(live: Live) -> KgApiClient:
    return KgApiClient(live.kg_url, api_key=API_KEY)


def facts(live: Live) -> dict[str, Any]:
    found: dict[str, Any] = json.loads(live.facts_file.read_text())
    return found


def ask(page: Any, text: str, *, kind: str = "subtask", mode: str = "separate", dataset: str = "alfred",
        k: int = 3) -> None:
    page.fill("[data-testid=ask-text]", text)
    page.select_option("[data-testid=ask-kind]", kind)
    page.select_option("[data-testid=ask-mode]", mode)
    page.select_option("[data-testid=ask-dataset]", dataset)
    page.fill("[data-testid=ask-k]", str(k))
    page.click("[data-testid=ask-submit]")


def open_file(page: Any, path: Path, dataset: str = "r2r", split: str = "val_seen") -> None:
    page.goto(page.url.split("#")[0] + "#/episodes")
    page.select_option("[data-testid=file-dataset]", dataset)
    page.fill("[data-testid=file-split]", split)
    page.set_input_files("[data-testid=file-input]", str(path))


def test_the_pages_types_are_those_of_the_openapi_document(tmp_path: Path) -> None:
    if not node_available() or not (FRONTEND / "node_modules" / ".bin" / "openapi-typescript").exists():
        pytest.fail("services/webapp/frontend/node_modules is missing: run scripts/setup.sh (npm ci)")
    out = tmp_path / "api.ts"
    subprocess.run([str(FRONTEND / "node_modules" / ".bin" / "openapi-typescript"), "../../../docs/openapi-web.json",
                    "--default-non-nullable", "false", "-o", str(out)], cwd=FRONTEND, check=True, capture_output=True)
    assert out.read_text() == (FRONTEND / "src" / "generated" / "api.ts").read_text(), (
        "services/webapp/frontend/src/generated/api.ts is stale: run `npm run generate` there")


def test_ask_a_subtask_see_the_hits_and_successors_and_expand_one(browser: Any, web_url: str, live: Live,
                                                                  clients_graph: GraphTruth) -> None:
    event = facts(live)["event"]
    with kg(live) as client:
        truth = client.retrieve(event["text"], k=3, mode="separate", dataset="alfred")
    hits = [h.event.uid for h in truth.hits]
    successors = {t.event.uid for h in truth.hits for t in h.successors} - set(hits)
    with page_of(browser, web_url) as page:
        ask(page, event["text"])
        page.wait_for_selector("[data-testid=hits-table]")
        assert [r.get_attribute("data-uid") for r in page.query_selector_all("[data-testid=hit-row]")] == hits
        assert hits[0] == event["uid"]
        assert page.locator("[data-testid=node-hit]").count() == 3
        drawn = {n.get_attribute("data-uid") for n in page.query_selector_all("[data-testid=node-successor]")}
        assert drawn == successors and successors
        # The edges out of the best hit: its most frequent successors, with the NEXT counts the tasks' steps give.
        labels = {e.get_attribute("data-to"): e.get_attribute("data-label")
                  for e in page.query_selector_all(f"path.edge.next[data-from='{hits[0]}']")}
        steps = {s["uid"]: s["count"] for s in event["successors"]}
        assert labels == {t.event.uid: f"NEXT {steps[t.event.uid]}" for t in truth.hits[0].successors} and labels

        # Expand a successor that has successors of its own: retrieve again with its text.
        target = next(uid for uid in sorted(successors) if clients_graph.successors(uid))
        with kg(live) as client:
            again = client.retrieve(_text_of(truth, target), k=3, mode="separate", dataset="alfred")
        same = next((h for h in again.hits if h.event.uid == target), again.hits[0])
        expected = {t.event.uid for t in same.successors}
        page.click(f"g.node.expandable[data-uid='{target}']")
        page.wait_for_selector(f"path.edge[data-from='{same.event.uid}']")
        assert {e.get_attribute("data-to") for e in page.query_selector_all(f"path.edge[data-from='{same.event.uid}']")
                } == expected
        assert page.locator(f"g.node.expandable[data-uid='{target}']").count() == 0
        save_screenshot(page, SHOTS, "web-ask.png")

        # A hit's provenance and its concept's page.
        page.click("[data-testid=hit-row] >> nth=0 >> a")
        page.wait_for_selector("[data-testid=event-detail]")
        page.click("[data-testid=concept-link]")
        page.wait_for_selector("[data-testid=concept-view]")
        assert page.locator("[data-testid=concept-successor]").count() >= 1


def _text_of(answer: Any, uid: str) -> str:
    return next(t.event.text for h in answer.hits for t in h.successors if t.event.uid == uid)


def test_a_concepts_page_shows_what_follows_it(browser: Any, web_url: str, live: Live) -> None:
    concept = facts(live)["concept"]
    with page_of(browser, f"{web_url}/#/concept/alfred/{concept['key'].replace(' ', '%20')}") as page:
        page.wait_for_selector("[data-testid=concept-view]")
        rows = page.query_selector_all("[data-testid=concept-successor]")
        truth = sorted((s["count"] for s in concept["successors"]), reverse=True)[:20]
        assert [int(r.query_selector_all("td")[1].inner_text()) for r in rows] == truth
        save_screenshot(page, SHOTS, "web-concept.png")


def test_a_task_shows_similar_tasks_and_their_first_subtasks(browser: Any, web_url: str, live: Live) -> None:
    task = facts(live)["task"]
    with page_of(browser, web_url) as page:
        ask(page, task["text"], kind="task")
        page.wait_for_selector("[data-testid=kg-graph]")
        assert page.locator("[data-testid=node-task]").count() == 3
        assert page.locator(f"g.node[data-uid='{task['steps'][0]['event']}']").count() == 1


def test_a_goals_plan_step_by_step_with_its_knowledge(browser: Any, web_url: str) -> None:
    with page_of(browser, f"{web_url}/#/plan") as page:
        page.fill("[data-testid=plan-task]", "Put a heated apple in the fridge.")
        page.click("[data-testid=plan-submit]")
        page.wait_for_selector("[data-testid=plan]")
        steps = page.locator("[data-testid=plan-step]")
        assert steps.count() >= 4
        assert "done" in steps.last.inner_text()
        assert "HeatObject(apple)" in page.locator("[data-testid=plan]").inner_text()
        steps.first.locator("summary").click()
        assert steps.first.locator("table.candidates tbody tr").count() >= 1
        save_screenshot(page, SHOTS, "web-plan.png")


def test_an_episodes_file_is_drawn_with_its_counts(browser: Any, web_url: str, runs: dict[str, Path]) -> None:
    records = json.loads(runs["episodes"].read_text())
    chosen = max(records, key=lambda r: (len(r["backtracks"]), len(r["moves"])))
    assert chosen["backtracks"], "the run has no backtrack to draw"
    with page_of(browser, web_url) as page:
        open_file(page, runs["episodes"])
        page.wait_for_selector("[data-testid=episode-row]")
        assert page.locator("[data-testid=episode-row]").count() == len(records)
        page.click(f"[data-testid=episode-row]:has-text('{chosen['instr_id']}')")
        page.wait_for_selector("[data-testid=floor-panel]")
        assert page.locator("line.move").count() == len(chosen["moves"])
        assert page.locator("line.move.walk_back").count() == sum(m["kind"] == "walk_back" for m in chosen["moves"])
        assert page.locator("line.gold-step").count() == len(chosen["gold_path"]) - 1
        assert page.locator("[data-testid=backtrack-mark]").count() == len(chosen["backtracks"])
        assert page.locator("[data-testid=piece]").count() == len(chosen["pieces"])
        assert page.locator("circle.r-point").count() == sum(m["r"] is not None for m in chosen["moves"])
        assert page.locator("line.bt-line").count() == len(chosen["backtracks"])
        assert page.locator("[data-testid=instruction]").inner_text() == chosen["instruction"]
        assert page.locator("[data-testid=missing-viewpoints]").count() == 0
        save_screenshot(page, SHOTS, "web-episodes.png")

        # The filters: success or failure, backtracked or not, the scan.
        shown = page.locator("[data-testid=episode-row]:visible")
        page.select_option("[data-testid=filter-outcome]", "success")
        assert shown.count() == sum(r["metrics"]["sr"] >= 1 for r in records)
        page.select_option("[data-testid=filter-outcome]", "")
        page.select_option("[data-testid=filter-backtracks]", "with")
        assert shown.count() == sum(bool(r["backtracks"]) for r in records)
        page.select_option("[data-testid=filter-backtracks]", "")
        page.select_option("[data-testid=filter-scan]", chosen["scan"])
        assert shown.count() == sum(r["scan"] == chosen["scan"] for r in records)


def test_a_trajectories_file_is_read_against_its_split(browser: Any, web_url: str, runs: dict[str, Path]) -> None:
    records = {r["instr_id"]: r for r in json.loads(runs["episodes"].read_text())}
    with page_of(browser, web_url) as page:
        open_file(page, runs["trajectories"])
        page.wait_for_selector("[data-testid=episode-row]")
        rows = page.query_selector_all("[data-testid=episode-row]")
        assert len(rows) == len(records)
        for row in rows:
            cells = [c.inner_text() for c in row.query_selector_all("span")]
            assert cells[2] == ("✓" if records[cells[0]]["metrics"]["sr"] >= 1 else "✗")
        rows[0].click()
        page.wait_for_selector("[data-testid=floor-panel]")
        first = records[rows[0].query_selector("span").inner_text()]
        assert page.locator("line.move").count() == len(first["agent_path"]) - 1


def test_an_unreadable_file_is_a_page_level_error_naming_the_file_and_record(browser: Any, web_url: str,
                                                                             runs: dict[str, Path]) -> None:
    trajectories = json.loads(runs["trajectories"].read_text())
    trajectories[1]["trajectory"][1][0] = "not-a-viewpoint"
    bad = write_json(runs["folder"] / "bad-trajectories.json", trajectories)
    broken = runs["folder"] / "broken.json"
    broken.write_text('[{"instr_id": "x", "agent_path": [')
    with page_of(browser, web_url) as page:
        open_file(page, bad)
        error = page.wait_for_selector("#file-error [data-testid=error]")
        assert error.inner_text().startswith(
            f"bad-trajectories.json: record 2 (instr_id {trajectories[1]['instr_id']}): trajectory.1: viewpoint "
            "not-a-viewpoint is not in scan")
        assert page.locator("[data-testid=episode-row]").count() == 0
        open_file(page, broken)
        page.wait_for_selector("#file-error [data-testid=error]:has-text('broken.json')")
        assert "broken.json: not JSON" in page.locator("#file-error").inner_text()


def test_a_plans_file_shows_each_plan_against_gold_with_its_first_divergence(browser: Any, web_url: str,
                                                                             runs: dict[str, Path]) -> None:
    gold = [("gotolocation", ("countertop",)), ("pickupobject", ("apple",)), ("gotolocation", ("microwave",)),
            ("heatobject", ("apple",))]
    frame = {"task_type": "pick_heat_then_place_in_recep", "obj": "apple", "recep": "fridge"}
    rows = [episode_row("heat/trial/ann0", "heat an apple", "pick_heat_then_place_in_recep", "FloorPlan1", gold, gold,
                        frame, frame),
            episode_row("heat/trial/ann1", "warm up an apple", "pick_heat_then_place_in_recep", "FloorPlan2", gold,
                        [*gold[:2], ("gotolocation", ("stoveburner",)), gold[3]], frame, frame)]
    plans = runs["folder"] / "plans.jsonl"
    plans.write_text("".join(json.dumps(r) + "\n" for r in rows))
    with page_of(browser, web_url) as page:
        open_file(page, plans)
        page.wait_for_selector("[data-testid=plans-table]")
        assert page.locator("[data-testid=plan-record]").count() == 2
        page.select_option("[data-testid=filter-exact]", "failed")
        assert page.locator("[data-testid=plan-record]:visible").count() == 1
        page.click("[data-testid=plan-record]:visible")
        divergence = page.wait_for_selector("[data-testid=divergence]")
        assert divergence.inner_text().split("\t")[:3] == ["2", "gotolocation(microwave)", "gotolocation(stoveburner)"]
        save_screenshot(page, SHOTS, "web-plans.png")


def test_a_thousand_episodes_open(browser: Any, web_url: str, runs: dict[str, Path],
                                  capsys: pytest.CaptureFixture[str]) -> None:
    thousand = write_json(runs["folder"] / "thousand.json", repeated(json.loads(runs["episodes"].read_text()), 1000))
    with page_of(browser, web_url) as page:
        open_file(page, runs["episodes"])   # the page's scripts loaded and warm, as a researcher's tab is
        page.wait_for_selector("[data-testid=episode-row]")
        started = time.perf_counter()
        page.set_input_files("[data-testid=file-input]", str(thousand))
        page.wait_for_function("document.querySelectorAll('[data-testid=episode-row]').length === 1000")
        wall = time.perf_counter() - started
        page_ms = page.evaluate("document.body.dataset.openedMs")
        phases = page.evaluate("document.body.dataset.openedPhases")
        assert page.locator("[data-testid=episodes-summary]").inner_text().startswith("thousand.json: 1000 episodes")
    with capsys.disabled():
        print(f"\nweb page: 1,000 episodes ({thousand.stat().st_size / 1e6:.1f} MB) opened in {wall:.2f} s "
              f"(the page's own count, file chosen to table laid out: {page_ms} ms: {phases})")


def test_an_unreachable_knowledge_service_is_shown_and_recovers_by_itself(browser: Any, live: Live) -> None:
    proxy = SwitchableProxy(live.kg_url)
    event = facts(live)["event"]
    with serve_web(proxy.url, live.planner_url) as url, page_of(browser, url) as page:
        banner = page.wait_for_selector("[data-testid=kg-unavailable]")
        assert "knowledge service unavailable" in banner.inner_text()
        ask(page, event["text"])
        error = page.wait_for_selector("#ask-result [data-testid=error]")
        assert error.inner_text().startswith("knowledge service unavailable")
        save_screenshot(page, SHOTS, "web-unavailable.png")
        proxy.on()
        try:
            page.wait_for_selector("[data-testid=kg-unavailable]", state="detached")
            ask(page, event["text"])
            page.wait_for_selector("[data-testid=hits-table]")
        finally:
            proxy.off()


def test_neo4j_browser_logs_in_runs_a_cookbook_query_and_shows_no_usage_banner(
        browser: Any, neo4j_server: Neo4jServer, clients_graph: GraphTruth, session_driver: neo4j.Driver) -> None:
    local = neo4j_server.local
    if local is None:
        pytest.skip("Neo4j Browser is checked on the local throw-away server (NEO4J_URI or Docker is in use)")
    recipe = next(r for r in RECIPES if not r.param_lines and "//" not in r.query)
    # What the Browser reads to decide on the banner: the server's client config.
    [row] = session_driver.execute_query("CALL dbms.clientConfig() YIELD name, value "
                                         "WHERE name = 'client.allow_telemetry' RETURN value")[0]
    assert row["value"] == "false"
    with page_of(browser, f"http://127.0.0.1:{local.http_port}/browser/") as page:  # type: ignore[attr-defined]
        page.wait_for_selector("[data-testid=boltaddress]")
        page.fill("[data-testid=boltaddress]", neo4j_server.uri)
        page.fill("[data-testid=username]", neo4j_server.user)
        page.fill("[data-testid=password]", TEST_PASSWORD)
        page.click("[data-testid=connect]")
        page.wait_for_selector("text=You are connected")
        page.locator("[data-testid=activeEditor] textarea").first.click()
        page.keyboard.insert_text(re.sub(r"\s+", " ", recipe.query))
        page.click("[data-testid=editor-Run]")
        page.wait_for_selector(f"[data-testid=frameContents] >> text={recipe.columns[0]}")
        assert page.locator("[data-testid=frameStatusbar]").first.inner_text().startswith("Started streaming")
        assert page.get_by_text(BANNER).count() == 0
