#!/usr/bin/env bash
# Retrains checkpoints/grocery: checkpoints/default (sandwich) fine-tuned with --init on 300
# perturbed expert episodes of grocery packing (the paper's cross-task adaptation; its few-shot
# curve, at 1-100 episodes, is `sgdt reproduce`'s cross_task study).
# Usage: bash scripts/retrain/retrain-grocery.sh [OUT] [EPISODES] [STEPS]
#        (default: checkpoints/grocery 300 3000)
# Training seeds 3000+ (< 10000; evaluation uses >= 10000); the expert's perturbations are
# every recipe's (sgdt.eval.reproduce.PERTURB).
# SGDT and PYTHON name the CLI and the interpreter (default: the repository's .venv);
# scripts/retrain/_common.sh sets them up.
set -euo pipefail
source "$(dirname "$0")/_common.sh"  # to the repository root; SGDT, PYTHON, PERTURB
OUT="${1:-checkpoints/grocery}"
EPISODES="${2:-300}"
STEPS="${3:-3000}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-grocery-data}/grocery-$EPISODES"
rm -rf "$DATA"
$SGDT collect grocery --episodes "$EPISODES" --seed 3000 $PERTURB --obs paper --out "$DATA"
$SGDT train "$DATA" --init checkpoints/default --out "$OUT" --steps "$STEPS" --lr 3e-4 --seed 0
# the optimizer state only serves --resume; the shipped checkpoint does not carry it
rm -f "$OUT/optimizer.safetensors"
