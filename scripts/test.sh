#!/usr/bin/env bash
# Runs the whole test suite on a fresh clone or after demo.sh: first the idempotent set-up the tests
# need (scripts/setup.sh --no-start --llm: venv, project, local Neo4j jars, the local LLM; finished
# steps are skipped), then the unit tests and the integration tests against a real Neo4j (a
# throw-away local server on free ports unless NEO4J_URI is set or a Docker engine answers). Fails
# when no test ran or when any real-Neo4j test was skipped. Extra arguments go to pytest.
set -uo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --no-start --llm || { echo "test.sh: set-up failed" >&2; exit 1; }
printf '\n== tests\n'
.venv/bin/pytest --require-integration "$@"
rc=$?
if [ $rc -eq 5 ]; then
  echo "test.sh: no tests were collected" >&2
  exit 1
fi
exit $rc
