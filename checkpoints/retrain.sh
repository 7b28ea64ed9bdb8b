#!/usr/bin/env bash
# Retrains checkpoints/default from scratch with the project's own commands.
# Usage: bash checkpoints/retrain.sh [OUT]   (default OUT: checkpoints/default)
# Data: perturbed expert episodes on training seeds (< 10000; evaluation uses >= 10000).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT="${1:-checkpoints/default}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-data}"
SGDT=.venv/bin/sgdt
rm -rf "$DATA"
$SGDT collect sandwich --items 5 --episodes 150 --seed 0 --noise 0.005 --detour 0.15 --hesitate 0.08 --miss 0.3 --obs paper --out "$DATA/sandwich-5"
$SGDT collect sandwich --items 6 --episodes 150 --seed 1000 --noise 0.005 --detour 0.15 --hesitate 0.08 --miss 0.3 --obs paper --out "$DATA/sandwich-6"
$SGDT collect sandwich --items 8 --episodes 150 --seed 2000 --noise 0.005 --detour 0.15 --hesitate 0.08 --miss 0.3 --obs paper --out "$DATA/sandwich-8"
$SGDT train "$DATA/sandwich-5" "$DATA/sandwich-6" "$DATA/sandwich-8" --out "$OUT" --steps 6000 --seed 0
# the optimizer state only serves --resume; the shipped checkpoint does not carry it
rm -f "$OUT/optimizer.safetensors"
