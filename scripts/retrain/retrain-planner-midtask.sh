#!/usr/bin/env bash
# Fine-tune the shipped planner adapter for execution replans: stage 3 on top of the shipped
# adapter (checkpoints/planner-lora/adapter.gguf; INIT= may name a distill-planner --out folder
# instead), on 150 problems from seed 1000 of sandwich-5, -6 and grocery,
# 60 % of them posed from the state the closed loop perceives after a knock, drop or move
# (sgdt distill-planner --midtask-share), the rest from their initial states so the first plans
# stay as they are; 120 steps. Output: checkpoints/planner-lora-midtask (adapter.gguf,
# training.json). Resumes: rerun after an interruption.
# Then: python benchmarks/bench_replan.py --episodes 10 (execution replans) and Table 1's free
# rows on test problems (sgdt evaluate-planner --adapter checkpoints/planner-lora-midtask).
# Usage: bash scripts/retrain/retrain-planner-midtask.sh   (SGDT names the CLI)
set -euo pipefail
cd "$(dirname "$0")/../.."
INIT=${INIT:-checkpoints/planner-lora}
OUT=${OUT:-runs/planner-lora-midtask}
DEST=${DEST:-checkpoints/planner-lora-midtask}
SGDT="${SGDT:-.venv/bin/sgdt}"
if [ ! -f "$INIT/checkpoint/progress.json" ] && [ ! -f "$INIT/adapter.gguf" ]; then
  echo "no $INIT: neither a distill-planner --out folder nor an adapter" >&2
  exit 6
fi
resume() { [ -f "$1/checkpoint/progress.json" ] && echo --resume || true; }
if [ ! -f "$OUT/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT" --init "$INIT" --tasks sandwich-5,sandwich-6,grocery \
    --problems 150 --seed 1000 --steps 120 --rank 16 --alpha 32 --lr 2e-4 --warmup 10 \
    --changed-share 0.3 --guided-share 0.3 --midtask-share 0.6 --targets canonical \
    --checkpoint-every 25 $(resume "$OUT")
fi
mkdir -p "$DEST"
cp "$OUT/adapter.gguf" "$OUT/training.json" "$DEST/"
