#!/usr/bin/env bash
# The guidance compiler's adapter (checkpoints/guidance-lora): a fresh LoRA on the embedded
# Gemma 3 270M, trained only on compile examples (sgdt distill-planner --compile-share 1): an
# operator's sentence about a training problem, drawn from the phrase grammar of
# sgdt.planner.distill.guidance, and the edits it means. 2000 problems from seed 5000 of every
# family, 1500 steps. No training sentence reads as a held-out paraphrase
# (benchmarks/guidance/paraphrases*.toml, --exclude-guidance). Resumes from runs/ after an interruption; OMP_NUM_THREADS= sets torch threads.
# Then: python benchmarks/bench_guidance.py --seed 20000 (validation) and --seed 10000 (test).
# Usage: bash scripts/retrain/retrain-guidance.sh   (SGDT names the CLI)
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=${OUT:-runs/guidance-lora}
DEST=${DEST:-checkpoints/guidance-lora}
SGDT="${SGDT:-.venv/bin/sgdt}"
resume() { [ -f "$1/checkpoint/progress.json" ] && echo --resume || true; }
if [ ! -f "$OUT/adapter.gguf" ]; then
  $SGDT distill-planner --out "$OUT" --tasks sandwich-5,sandwich-6,sandwich-8,grocery \
    --problems 2000 --seed 5000 --steps 1500 --rank 16 --alpha 32 --lr 3e-4 --warmup 20 \
    --changed-share 0 --guided-share 0 --compile-share 1 --targets canonical \
    --exclude-guidance "$(ls benchmarks/guidance/paraphrases*.toml | paste -sd,)" \
    --checkpoint-every 50 $(resume "$OUT")
fi
[ -n "${NO_COPY:-}" ] && exit 0
mkdir -p "$DEST"
cp "$OUT/adapter.gguf" "$OUT/training.json" "$DEST/"
