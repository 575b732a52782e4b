"""Both services against their own OpenAPI documents, over real HTTP on a real Neo4j: schemathesis
with every check on (server errors, status codes, content types, headers and bodies as documented,
schema-valid requests accepted, schema-invalid ones refused, auth as declared, ...), positive and
negative cases, a fixed seed, deterministic; any finding fails. With the API key unset, and set
(schemathesis then sends it; tests/integration/contract/test_api_key.py checks the refusals)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.integration.contract.conftest import Services
from tests.integration.contract.contract_harness import API_KEY, run_schemathesis

pytestmark = [pytest.mark.integration, pytest.mark.slow]

MIN_CASES = 1000
# Cases per operation in the fuzzing phase (the examples and coverage phases add theirs). Without
# a key, 500 per operation on both services; with the key set (the same operations, the key sent
# along; tests/integration/contract/test_api_key.py checks the refusals) fewer: about 1,400 cases
# for kg_api's 11 operations, 1,100 for the planner's 4 (two of them bodiless).
MAX_EXAMPLES = {("kg_api", False): 500, ("planner", False): 500, ("kg_api", True): 60, ("planner", True): 300}


# At 500 cases an operation kg_api's run (7,926 cases) took 12 min 9 s under a load average of 9-10
# on the 2-core machine, past the suite's 10-minute default.
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("keyed", [False, True], ids=["no-key", "key-set"])
@pytest.mark.parametrize("service", ["kg_api", "planner"])
def test_the_service_does_what_its_openapi_document_says(live: dict[bool, Services], service: str, keyed: bool,
                                                         tmp_path: Path) -> None:
    services = live[keyed]
    url = services.kg_url if service == "kg_api" else services.planner_url
    headers = {"X-API-Key": API_KEY} if keyed and service == "kg_api" else None
    run = run_schemathesis(url, MAX_EXAMPLES[service, keyed], tmp_path, headers)
    report = run.report
    print(f"{service} ({'key set' if keyed else 'no key'}): {run.generated} cases, "  # shown with -rP
          f"{report['operations']['tested']} operations, phases {report['phases']}, {report['running_time']:.1f} s")
    assert report["exit_code"] == 0 and not report["failures"] and not report["errors"], run.summary()
    assert report["operations"]["tested"] == report["operations"]["total"], run.summary()
    for phase in ("examples", "coverage", "fuzzing"):
        assert report["phases"][phase]["status"] == "success", (phase, run.summary())
    assert run.generated >= MIN_CASES, run.summary()
