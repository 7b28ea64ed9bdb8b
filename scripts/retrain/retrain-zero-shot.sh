#!/usr/bin/env bash
# Retrains checkpoints/zero-shot-5-6: the default's recipe on 5- and 6-item data only (the
# paper's zero-shot study: it is evaluated on 8-item sandwiches, which it never saw).
# Usage: bash scripts/retrain/retrain-zero-shot.sh [OUT]
#        (default OUT: checkpoints/zero-shot-5-6)
# The data are the default's first two datasets (the same seeds and perturbations,
# sgdt.eval.reproduce.PERTURB), so `sgdt reproduce --profile paper` recognises this checkpoint
# by its recorded data hashes and config.
# SGDT and PYTHON name the CLI and the interpreter (default: the repository's .venv);
# scripts/retrain/_common.sh sets them up.
set -euo pipefail
source "$(dirname "$0")/_common.sh"  # to the repository root; SGDT, PYTHON, PERTURB
OUT="${1:-checkpoints/zero-shot-5-6}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-zero-shot-data}"
rm -rf "$DATA"
collect_sandwich 5 0
collect_sandwich 6 1000
$SGDT train "$DATA/sandwich-5" "$DATA/sandwich-6" --out "$OUT" --steps 6000 --seed 0
rm -f "$OUT/optimizer.safetensors"
