#!/usr/bin/env bash
# Retrains checkpoints/default from scratch with the project's own commands.
# Usage: bash scripts/retrain/retrain.sh [OUT]   (default OUT: checkpoints/default)
# Data: perturbed expert episodes on training seeds (< 10000; evaluation uses >= 10000), with
# the expert's perturbations of every recipe (sgdt.eval.reproduce.PERTURB), so that
# `sgdt reproduce --profile paper` collects the same data and recognises this checkpoint.
# SGDT and PYTHON name the CLI and the interpreter (default: the repository's .venv).
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT="${1:-checkpoints/default}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-data}"
SGDT="${SGDT:-.venv/bin/sgdt}"
PYTHON="${PYTHON:-.venv/bin/python}"
PERTURB=$("$PYTHON" -c "from sgdt.eval.reproduce import perturb_flags; print(perturb_flags())")
rm -rf "$DATA"
$SGDT collect sandwich --items 5 --episodes 150 --seed 0 $PERTURB --obs paper --out "$DATA/sandwich-5"
$SGDT collect sandwich --items 6 --episodes 150 --seed 1000 $PERTURB --obs paper --out "$DATA/sandwich-6"
$SGDT collect sandwich --items 8 --episodes 150 --seed 2000 $PERTURB --obs paper --out "$DATA/sandwich-8"
$SGDT train "$DATA/sandwich-5" "$DATA/sandwich-6" "$DATA/sandwich-8" --out "$OUT" --steps 6000 --seed 0
# the optimizer state only serves --resume; the shipped checkpoint does not carry it
rm -f "$OUT/optimizer.safetensors"
