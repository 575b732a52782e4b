#!/usr/bin/env bash
# The main job end to end on the bundled data with local defaults: set up, start the local Neo4j,
# build the fused graph from the train splits of ALFRED, R2R and REVERIE, print its statistics.
# DATA=<dir> SPLIT=<split> override the dataset folder and split.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-../shared/data}
SPLIT=${SPLIT:-train}
bash scripts/setup.sh
.venv/bin/eventkg ingest --data "$DATA" --datasets alfred,r2r,reverie --split "$SPLIT"
.venv/bin/eventkg kg stats
