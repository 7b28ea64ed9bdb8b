#!/usr/bin/env bash
# The planner adapter for cube sorting (issue 32): fine-tuned from the shipped adapter
# (checkpoints/planner-lora/adapter.gguf, which already writes PICK/PUT lines) on sorting
# problems alone: 450 problems from seed 0 of `sort` (any placement; the training split's
# 113 layouts, RoCo's own 18 held out for validation and test, and passing over a layout
# whose mirror image is an evaluation problem: docs/splits.md), canonical targets (the
# family's exact optimal plans, handovers included) written cube first
# (prompts/formats/cube-sorting.txt), 450 steps at lr 1e-3.
# Output: checkpoints/planner-lora-sort (adapter.gguf, training.json).
# Resumes: rerun after an interruption (from the runs/ checkpoint); skipped when its adapter
# exists. OMP_NUM_THREADS= sets torch threads (default: all cores); PROBLEMS, STEPS and LR
# and RETARGET override the recipe (the first adapter's: PROBLEMS=240 STEPS=300 LR=3e-4).
# Then, on validation: sgdt evaluate-planner --tasks sort,sort-roco,sort-far --seed 20000 \
#   --problems 20 --adapter runs/planner-lora-sort/adapter.gguf --out runs/table1-sort-validation
# Usage: bash scripts/retrain/retrain-planner-sort.sh   (SGDT names the CLI)
set -euo pipefail
cd "$(dirname "$0")/../.."
INIT=${INIT:-checkpoints/planner-lora}
OUT=${OUT:-runs/planner-lora-sort}
DEST=${DEST:-checkpoints/planner-lora-sort}
SGDT="${SGDT:-.venv/bin/sgdt}"
PROBLEMS=${PROBLEMS:-450}
STEPS=${STEPS:-450}
LR=${LR:-1e-3}
RETARGET=${RETARGET:-0}  # share of problems posed with other target panels (goal_variant)
resume() { [ -f "$1/checkpoint/progress.json" ] && echo --resume || true; }
if [ ! -f "$OUT/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT" --init "$INIT" --tasks sort \
    --problems "$PROBLEMS" --seed 0 --steps "$STEPS" --rank 16 --alpha 32 --lr "$LR" \
    --warmup 20 --targets canonical --retarget-share "$RETARGET" --checkpoint-every 25 \
    $(resume "$OUT")
fi
[ -n "${NO_COPY:-}" ] && exit 0
mkdir -p "$DEST"
cp "$OUT/adapter.gguf" "$OUT/training.json" "$DEST/"
