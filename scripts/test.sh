#!/usr/bin/env bash
# Runs the whole test suite: unit tests and the integration tests against a real Neo4j (a throw-away
# local server unless NEO4J_URI is set or a Docker engine answers). Fails when no test ran or when
# any real-Neo4j test was skipped. Extra arguments go to pytest.
set -uo pipefail
cd "$(dirname "$0")/.."
.venv/bin/pytest --require-integration "$@"
rc=$?
if [ $rc -eq 5 ]; then
  echo "test.sh: no tests were collected" >&2
  exit 1
fi
exit $rc
