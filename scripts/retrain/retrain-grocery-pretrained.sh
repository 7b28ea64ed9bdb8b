#!/usr/bin/env bash
# Retrains checkpoints/grocery-pretrained: the default's recipe on grocery data only (450
# episodes, 6000 steps), the starting point of the grocery -> 5-item sandwich few-shot curve.
# Usage: bash scripts/retrain/retrain-grocery-pretrained.sh [OUT]
#        (default OUT: checkpoints/grocery-pretrained)
# `sgdt reproduce --profile paper` recognises it by its recorded data hash and config (the
# expert's perturbations are every recipe's, sgdt.eval.reproduce.PERTURB).
# SGDT and PYTHON name the CLI and the interpreter (default: the repository's .venv);
# scripts/retrain/_common.sh sets them up.
set -euo pipefail
source "$(dirname "$0")/_common.sh"  # to the repository root; SGDT, PYTHON, PERTURB
OUT="${1:-checkpoints/grocery-pretrained}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-grocery-pretrained-data}"
rm -rf "$DATA"
$SGDT collect grocery --episodes 450 --seed 4000 $PERTURB --obs paper --out "$DATA/grocery-450"
$SGDT train "$DATA/grocery-450" --out "$OUT" --steps 6000 --seed 0
rm -f "$OUT/optimizer.safetensors"
