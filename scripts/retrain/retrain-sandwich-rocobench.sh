#!/usr/bin/env bash
# Trains a GCDT for sandwich making in RoCoBench's own MuJoCo scene (the UR5e with suction and
# the humanoid, driven through their servos, RoCo's welds, MuJoCo's contacts): fine-tuned from
# checkpoints/default (the PyBullet scene's sandwich GCDT; the same observation, subgoal and
# action tokens) on perturbed expert episodes of 5, 6 and 8 items on the training split's
# layouts (the default's own seeds: 0, 1000, 2000) collected in RoCoBench's scene.
# Usage: bash scripts/retrain/retrain-sandwich-rocobench.sh [OUT] [EPISODES] [STEPS]
#        (default: runs/sandwich-rocobench 80 3000; EPISODES per size)
# Needs a RoCo checkout: $SGDT_ROCOBENCH, else ../shared/rocobench beside the repository.
# The expert's perturbations are every recipe's (sgdt.eval.reproduce.PERTURB). Rerun after an
# interruption: a finished dataset is kept, training resumes from its last checkpoint.
set -euo pipefail
source "$(dirname "$0")/_common.sh"  # to the repository root; SGDT, PYTHON, PERTURB
OUT="${1:-runs/sandwich-rocobench}"
EPISODES="${2:-80}"
STEPS="${3:-3000}"
ROCO="${SGDT_ROCOBENCH:-../shared/rocobench}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-sandwich-rocobench-data}"
for size_seed in 5:0 6:1000 8:2000; do
  items="${size_seed%%:*}" seed="${size_seed##*:}"
  collect_once "$DATA/sandwich-$items-$EPISODES" sandwich --items "$items" --sim rocobench \
    --rocobench "$ROCO" --episodes "$EPISODES" --seed "$seed" $PERTURB --obs paper --workers 2
done
train_resumable "$OUT" "$DATA/sandwich-5-$EPISODES" "$DATA/sandwich-6-$EPISODES" \
  "$DATA/sandwich-8-$EPISODES" -- --steps "$STEPS" --lr 3e-4 --init checkpoints/default
