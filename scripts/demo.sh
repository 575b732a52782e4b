#!/usr/bin/env bash
# The main job end to end on the bundled data with local defaults: set up, start the local Neo4j,
# build the fused graph from the train splits of ALFRED, R2R and REVERIE, print its statistics,
# serve the knowledge service and evaluate the kg planner on an ALFRED split from the goal alone.
# DATA=<dir> SPLIT=<train split> EVAL_SPLIT=<ALFRED split> NAV_SPLIT=<R2R / REVERIE split> override the dataset
# folder and splits; NAV_DATASETS (r2r,reverie) and NAV_SEEDS (0) choose the navigation runs.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${DATA:-../shared/data}
SPLIT=${SPLIT:-train}
EVAL_SPLIT=${EVAL_SPLIT:-valid_seen}
NAV_SPLIT=${NAV_SPLIT:-val_seen}
PORT=${EVENTKG_KG_API_PORT:-8100}
bash scripts/setup.sh
.venv/bin/eventkg ingest --data "$DATA" --datasets alfred,r2r,reverie --split "$SPLIT"
.venv/bin/eventkg kg stats

.venv/bin/eventkg serve kg-api --port "$PORT" > .neo4j/kg-api.log 2>&1 &
kg_pid=$!
trap 'kill $kg_pid 2>/dev/null || true' EXIT
for _ in $(seq 120); do
  .venv/bin/python -c "import httpx, sys; sys.exit(httpx.get('http://127.0.0.1:$PORT/readyz').status_code != 200)" \
    2>/dev/null && break
  kill -0 $kg_pid 2>/dev/null || { echo "demo: kg-api exited, see .neo4j/kg-api.log" >&2; exit 1; }
  sleep 1
done
.venv/bin/eventkg eval plan --alfred "$DATA" --split "$EVAL_SPLIT" --train-split "$SPLIT" \
  --policy kg --mode planS --backtrack --kg-url "http://127.0.0.1:$PORT"

# The learned R2R/REVERIE action model (docs/navigation.md): trained when its checkpoint is missing,
# or from another version of the model (load_checkpoint refuses it). NAV_SEEDS=0,1,2 trains a seed
# ensemble (seed 0 into $MODEL, seed S into <MODEL>-sS.pt), evaluated as one model.
MODEL=${EVENTKG_DEMO_ACTION_MODEL:-runs/action-model.pt}
NAV_SEEDS=${NAV_SEEDS:-0}
NAV_DATASETS=${NAV_DATASETS:-r2r,reverie}
models=()
for seed in ${NAV_SEEDS//,/ }; do
  if [ "$seed" = 0 ]; then path=$MODEL; else path=${MODEL%.pt}-s$seed.pt; fi
  if ! .venv/bin/python -c "import sys, pathlib; from services.agent.nav_model.checkpoint import load_checkpoint; load_checkpoint(pathlib.Path(sys.argv[1]))" "$path" 2>/dev/null; then
    echo "demo: training the action model (seed $seed) into $path (missing or from another version)"
    .venv/bin/eventkg train action-model --data "$DATA" --datasets r2r,reverie --split "$SPLIT" \
      --seed "$seed" --out "$path"
  fi
  models+=("$path")
done
model_arg=$(IFS=,; echo "${models[*]}")
# R2R with the paper's backtracking rule; REVERIE with its defaults for a learned model (the cautious
# rule, the goal ended only with the target in view).
for dataset in ${NAV_DATASETS//,/ }; do
  .venv/bin/eventkg eval nav --data "$DATA" --dataset "$dataset" --split "$NAV_SPLIT" --model "$model_arg" \
    --backtrack --quiet
done
