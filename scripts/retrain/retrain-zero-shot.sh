#!/usr/bin/env bash
# Retrains checkpoints/zero-shot-5-6: the default's recipe on 5- and 6-item data only (the
# paper's zero-shot study: it is evaluated on 8-item sandwiches, which it never saw).
# Usage: bash scripts/retrain/retrain-zero-shot.sh [OUT]
#        (default OUT: checkpoints/zero-shot-5-6)
# The data are the default's first two datasets (the same seeds and perturbations,
# sgdt.eval.reproduce.PERTURB), so `sgdt reproduce --profile paper` recognises this checkpoint
# by its recorded data hashes and config.
# SGDT and PYTHON name the CLI and the interpreter (default: the repository's .venv).
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT="${1:-checkpoints/zero-shot-5-6}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-zero-shot-data}"
SGDT="${SGDT:-.venv/bin/sgdt}"
PYTHON="${PYTHON:-.venv/bin/python}"
PERTURB=$("$PYTHON" -c "from sgdt.eval.reproduce import perturb_flags; print(perturb_flags())")
rm -rf "$DATA"
$SGDT collect sandwich --items 5 --episodes 150 --seed 0 $PERTURB --obs paper --out "$DATA/sandwich-5"
$SGDT collect sandwich --items 6 --episodes 150 --seed 1000 $PERTURB --obs paper --out "$DATA/sandwich-6"
$SGDT train "$DATA/sandwich-5" "$DATA/sandwich-6" --out "$OUT" --steps 6000 --seed 0
rm -f "$OUT/optimizer.safetensors"
