#!/usr/bin/env bash
# Retrain the planner's LoRA adapter checkpoints/planner-lora on the embedded Gemma 3 270M
# (43 minutes on a 2-core AMD EPYC: stage 1 34 min, stage 2 9 min; it reproduces the shipped
# adapter byte for byte). No 8-item sandwich in
# either stage, so the 8-item column of Table 1 is zero-shot.
# Stage 1 -> runs/planner-lora: 450 training problems (seeds from 0: 5- and 6-item sandwiches,
#   half with 1-3 changed items, and grocery, 30 % with slot guidance), 450 steps.
# Stage 2 -> checkpoints/planner-lora (the default): stage 1 fine-tuned on 100 more problems
#   (seeds from 600), half grocery and 80 % of those guided (stage 1 followed an operator's slot
#   choice in 20 % of held-out problems), the rest 5- and 6-item sandwiches; 100 steps.
# Both stages pass over problems whose content an evaluation problem has (sgdt.symbolic.splits),
#   so stage 1 draws its 450 from seeds 0-524.
# PROMPTS names another prompts folder to train on (e.g. examples/prompts-no-digest), DEST
#   the checkpoint folder it goes to and OUT the run folder (give each recipe its own: a
#   stage whose OUT holds a finished adapter is not run again).
# Each stage resumes: rerun the script after an interruption (it passes --resume when a
# checkpoint is there).
# Usage: bash scripts/retrain/retrain-planner.sh   (SGDT names the CLI; default: the
# repository's .venv)
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-runs/planner-lora}
DEST=${DEST:-checkpoints/planner-lora}
PROMPTS_FLAG=${PROMPTS:+--prompts $PROMPTS}
SGDT="${SGDT:-.venv/bin/sgdt}"
resume() { [ -f "$1/checkpoint/progress.json" ] && echo --resume || true; }
if [ ! -f "$OUT/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT" --tasks sandwich-5,sandwich-6,grocery \
    --problems 450 --seed 0 --steps 450 --rank 16 --alpha 32 --lr 4e-4 \
    --changed-share 0.5 --guided-share 0.3 --targets canonical --checkpoint-every 50 $PROMPTS_FLAG $(resume "$OUT")
fi
if [ ! -f "$OUT-guided/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT-guided" --init "$OUT" \
    --tasks grocery,grocery,sandwich-5,sandwich-6 --problems 100 --seed 600 --steps 100 \
    --rank 16 --alpha 32 --lr 2e-4 --warmup 10 --changed-share 0.5 --guided-share 0.8 \
    --targets canonical --checkpoint-every 25 $PROMPTS_FLAG $(resume "$OUT-guided")
fi
mkdir -p "$DEST"
cp "$OUT-guided/adapter.gguf" "$OUT-guided/training.json" "$DEST/"
