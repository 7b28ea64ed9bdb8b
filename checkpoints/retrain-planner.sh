#!/usr/bin/env bash
# Retrain the planner's LoRA adapters on the embedded Gemma 3 270M (about 70 minutes on 2 cores).
# Stage 1 -> checkpoints/planner-lora-zero-shot: 700 training problems (seeds 0-699: 5- and
#   6-item sandwiches, half with 1-3 changed items, and grocery, 30 % with slot guidance; no
#   8-item sandwich, so its column is zero-shot), 700 steps.
# Stage 2 -> checkpoints/planner-lora (the default): stage 1 fine-tuned on 240 more problems
#   (seeds 700-939) that include 8-item sandwiches, 160 steps.
# Each stage resumes: rerun the script after an interruption (it passes --resume when a
# checkpoint is there).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/planner-lora}
SGDT=.venv/bin/sgdt
resume() { [ -f "$1/checkpoint/progress.json" ] && echo --resume || true; }
if [ ! -f "$OUT/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT" --tasks sandwich-5,sandwich-6,grocery \
    --problems 700 --seed 0 --steps 700 --rank 16 --alpha 32 --lr 4e-4 \
    --changed-share 0.5 --guided-share 0.3 --targets canonical --checkpoint-every 50 $(resume "$OUT")
fi
mkdir -p checkpoints/planner-lora-zero-shot checkpoints/planner-lora
cp "$OUT/adapter.gguf" "$OUT/training.json" checkpoints/planner-lora-zero-shot/
if [ ! -f "$OUT-8/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT-8" --init "$OUT" \
    --tasks sandwich-5,sandwich-6,sandwich-8,grocery --problems 240 --seed 700 --steps 160 \
    --rank 16 --alpha 32 --lr 2e-4 --warmup 10 --changed-share 0.5 --guided-share 0.3 \
    --targets canonical --checkpoint-every 40 $(resume "$OUT-8")
fi
cp "$OUT-8/adapter.gguf" "$OUT-8/training.json" checkpoints/planner-lora/
