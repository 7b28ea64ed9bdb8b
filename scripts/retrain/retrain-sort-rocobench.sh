#!/usr/bin/env bash
# Trains a GCDT for cube sorting in RoCoBench's own MuJoCo scene (servo-driven arms, RoCo's
# welds, MuJoCo's contacts): fine-tuned from checkpoints/sort (the PyBullet scene's three-arm
# GCDT; the same observation, subgoal and action tokens) on perturbed expert episodes of the
# training split's layouts collected in RoCoBench's scene.
# Usage: bash scripts/retrain/retrain-sort-rocobench.sh [OUT] [EPISODES] [STEPS]
#        (default: runs/sort-rocobench 240 3000)
# Needs a RoCo checkout: $SGDT_ROCOBENCH, else ../shared/rocobench beside the repository.
# Training seeds 0+ (< 10000); the expert's perturbations are every recipe's
# (sgdt.eval.reproduce.PERTURB). Rerun after an interruption: training resumes from its last
# checkpoint (the data are collected again only when missing).
set -euo pipefail
source "$(dirname "$0")/_common.sh"  # to the repository root; SGDT, PYTHON, PERTURB
OUT="${1:-runs/sort-rocobench}"
EPISODES="${2:-240}"
STEPS="${3:-3000}"
ROCO="${SGDT_ROCOBENCH:-../shared/rocobench}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-sort-rocobench-data}/sort-$EPISODES"
collect_once "$DATA" sort --sim rocobench --rocobench "$ROCO" --episodes "$EPISODES" --seed 0 \
  $PERTURB --obs paper --workers 2
train_resumable "$OUT" "$DATA" -- --steps "$STEPS" --lr 3e-4 --init checkpoints/sort
