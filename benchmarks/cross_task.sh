#!/usr/bin/env bash
# Few-shot cross-task adaptation (the paper's Fig. "cross_task", blue curve): the sandwich
# checkpoint fine-tuned with --init on 10, 30 and 100 grocery episodes, against the sandwich
# checkpoint zero-shot, on 100 held-out grocery episodes (seeds 10000+).
# Usage: bash benchmarks/cross_task.sh [OUT]   (default OUT: benchmarks/results/gcdt/cross-task)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-benchmarks/results/gcdt/cross-task}"
export SGDT_RETRAIN_DATA=runs/cross-task-data
columns=(--checkpoint checkpoints/default)
for E in 10 30 100; do
  bash scripts/retrain/retrain-grocery.sh "runs/cross-task/grocery-$E" "$E" 1500  # the curve's recipe
  columns+=(--checkpoint "runs/cross-task/grocery-$E")
done
OMP_NUM_THREADS=1 .venv/bin/sgdt evaluate grocery "${columns[@]}" --episodes 100 --seed 10000 --out "$OUT"
