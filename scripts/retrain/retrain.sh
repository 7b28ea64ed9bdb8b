#!/usr/bin/env bash
# Retrains checkpoints/default from scratch with the project's own commands.
# Usage: bash scripts/retrain/retrain.sh [OUT]   (default OUT: checkpoints/default)
# Data: perturbed expert episodes on training seeds (< 10000; evaluation uses >= 10000), with
# the expert's perturbations of every recipe (sgdt.eval.reproduce.PERTURB), so that
# `sgdt reproduce --profile paper` collects the same data and recognises this checkpoint.
# SGDT and PYTHON name the CLI and the interpreter (default: the repository's .venv);
# scripts/retrain/_common.sh sets them up.
set -euo pipefail
source "$(dirname "$0")/_common.sh"  # to the repository root; SGDT, PYTHON, PERTURB
OUT="${1:-checkpoints/default}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-data}"
rm -rf "$DATA"
collect_sandwich 5 0
collect_sandwich 6 1000
collect_sandwich 8 2000
$SGDT train "$DATA/sandwich-5" "$DATA/sandwich-6" "$DATA/sandwich-8" --out "$OUT" --steps 6000 --seed 0
# the optimizer state only serves --resume; the shipped checkpoint does not carry it
rm -f "$OUT/optimizer.safetensors"
