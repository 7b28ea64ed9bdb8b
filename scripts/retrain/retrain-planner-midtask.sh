#!/usr/bin/env bash
# The planner adapter for execution replans, in two fine-tuning stages on top of the shipped
# adapter (checkpoints/planner-lora/adapter.gguf):
#   stage 3a: 150 problems from seed 1000 of sandwich-5, -6 and grocery, 60 % of them posed
#     from the state the closed loop perceives after a knock, drop or move
#     (sgdt distill-planner --midtask-share), the rest from their initial states; 120 steps;
#   stage 3b (from 3a): 320 problems from seed 2000 of sandwich-5, -6, -8 and grocery, 80 %
#     mid-task; 320 steps. sandwich-8 is in: this adapter answers execution replans only, first
#     plans keep the shipped adapter, whose Table 1 zero-shot column stays zero-shot.
#   stage 3c (from 3b, its run or its copy in DEST; STAGES=c or abc): 240 problems from seed 3000, 80 % mid-task, 60 % of those
#     from a perceived state in which an arm holds an item (--midtask-held-share): most of 3b's
#     validation misses were a PICK by an arm that already held one; 240 steps.
# Output: checkpoints/planner-lora-midtask (adapter.gguf, training.json of the last stage).
# Resumes: rerun after an interruption (each stage from its runs/ checkpoint); a stage whose
# adapter exists is skipped. OMP_NUM_THREADS= sets torch threads (default: all cores).
# Then: python benchmarks/bench_replan.py --episodes 10 --seed 20000 --adapter ... (validation).
# Usage: bash scripts/retrain/retrain-planner-midtask.sh   (SGDT names the CLI)
set -euo pipefail
cd "$(dirname "$0")/../.."
INIT=${INIT:-checkpoints/planner-lora}
OUT_A=${OUT_A:-runs/planner-lora-midtask}
OUT=${OUT:-runs/planner-lora-midtask-b}
OUT_C=${OUT_C:-runs/planner-lora-midtask-c}
STAGES=${STAGES:-ab}
DEST=${DEST:-checkpoints/planner-lora-midtask}
SGDT="${SGDT:-.venv/bin/sgdt}"
if [ ! -f "$INIT/checkpoint/progress.json" ] && [ ! -f "$INIT/adapter.gguf" ]; then
  echo "no $INIT: neither a distill-planner --out folder nor an adapter" >&2
  exit 6
fi
resume() { [ -f "$1/checkpoint/progress.json" ] && echo --resume || true; }
if [[ "$STAGES" == *a* ]] && [ ! -f "$OUT_A/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT_A" --init "$INIT" --tasks sandwich-5,sandwich-6,grocery \
    --problems 150 --seed 1000 --steps 120 --rank 16 --alpha 32 --lr 2e-4 --warmup 10 \
    --changed-share 0.3 --guided-share 0.3 --midtask-share 0.6 --targets canonical \
    --checkpoint-every 25 $(resume "$OUT_A")
fi
if [[ "$STAGES" == *b* ]] && [ ! -f "$OUT/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT" --init "$OUT_A" \
    --tasks sandwich-5,sandwich-6,sandwich-8,grocery \
    --problems 320 --seed 2000 --steps 320 --rank 16 --alpha 32 --lr 2e-4 --warmup 10 \
    --changed-share 0.3 --guided-share 0.3 --midtask-share 0.8 --targets canonical \
    --checkpoint-every 20 $(resume "$OUT")
fi
LAST="$OUT"
if [[ "$STAGES" == *c* ]]; then
  if [ ! -f "$OUT_C/adapter.gguf" ]; then
    INIT_C="$OUT"; [ -f "$OUT/adapter.gguf" ] || INIT_C="$DEST"   # 3b's run or its copy
    $SGDT distill-planner --out "$OUT_C" --init "$INIT_C" \
      --tasks sandwich-5,sandwich-6,sandwich-8,grocery \
      --problems 240 --seed 3000 --steps 240 --rank 16 --alpha 32 --lr 2e-4 --warmup 10 \
      --changed-share 0.3 --guided-share 0.3 --midtask-share 0.8 --midtask-held-share 0.6 \
      --targets canonical --checkpoint-every 20 $(resume "$OUT_C")
  fi
  LAST="$OUT_C"
fi
[ -n "${NO_COPY:-}" ] && exit 0
mkdir -p "$DEST"
cp "$LAST/adapter.gguf" "$LAST/training.json" "$DEST/"
