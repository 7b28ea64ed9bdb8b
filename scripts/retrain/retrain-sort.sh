#!/usr/bin/env bash
# Trains checkpoints/sort from scratch: the GCDT that acts for cube sorting's three arms (its
# subgoal and action tokens hold 9 numbers, so no two-arm checkpoint can be its start), on 900
# perturbed expert episodes of the training split's any-placement layouts (RoCo's own 18
# layouts are held out for validation and test), each following a random shortest plan.
# Usage: bash scripts/retrain/retrain-sort.sh [OUT] [EPISODES] [STEPS]
#        (default: checkpoints/sort 900 8000)
# Training seeds 0+ (< 10000; evaluation uses >= 10000); the expert's perturbations are every
# recipe's (sgdt.eval.reproduce.PERTURB). Rerun after an interruption: training resumes from
# its last checkpoint (the data are collected again only when missing).
# SGDT and PYTHON name the CLI and the interpreter (default: the repository's .venv);
# scripts/retrain/_common.sh sets them up.
set -euo pipefail
source "$(dirname "$0")/_common.sh"  # to the repository root; SGDT, PYTHON, PERTURB
OUT="${1:-checkpoints/sort}"
EPISODES="${2:-900}"
STEPS="${3:-8000}"
DATA="${SGDT_RETRAIN_DATA:-runs/retrain-sort-data}/sort-$EPISODES"
collect_once "$DATA" sort --episodes "$EPISODES" --seed 0 $PERTURB --obs paper
train_resumable "$OUT" "$DATA" -- --steps "$STEPS"  # the shipped checkpoint carries no optimizer
