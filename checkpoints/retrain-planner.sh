#!/usr/bin/env bash
# Retrain checkpoints/planner-lora: a LoRA on the embedded Gemma 3 270M, distilled from optimal
# plans of 700 training problems (seeds 0-699: 5- and 6-item sandwiches, half with 1-3 changed
# items, and grocery, 30 % with slot guidance; no 8-item sandwich). About 55 minutes on 2 cores.
# Resumable: rerun with --resume after an interruption.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/planner-lora}
.venv/bin/sgdt distill-planner --out "$OUT" --tasks sandwich-5,sandwich-6,grocery \
  --problems 700 --seed 0 --steps 700 --rank 16 --alpha 32 --lr 4e-4 \
  --changed-share 0.5 --guided-share 0.3 --targets canonical --checkpoint-every 50 "$@"
mkdir -p checkpoints/planner-lora
cp "$OUT/adapter.gguf" "$OUT/training.json" checkpoints/planner-lora/
