#!/usr/bin/env bash
# Table 1 as committed in benchmarks/results/planner/: the shipped adapters and the base model on
# held-out seeds (10000 and above), every row appended into one report.
#   adapter, free decoding: 20 problems per task family (the rows the goals are set on)
#   (no 8-item sandwich in the adapter's training: that column is zero-shot)
#   adapter, state decoding; base model, free and state decoding: 2 per family
#   adapter, grammar decoding: 1 per family (slow with the 262k-word vocabulary)
#   base model, grammar decoding: left out (each draft writes well-formed actions up to its
#   length cap at under 2 tokens/s: minutes per problem: 80-1,700 s measured)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-benchmarks/results/planner}
TASKS=sandwich-5,sandwich-6,sandwich-8,grocery,sandwich-changed,grocery-guided
SGDT=.venv/bin/sgdt
$SGDT evaluate-planner --tasks "$TASKS" --problems 20 --seed 10000 --decoding free \
  --adapter default --out "$OUT" --append
$SGDT evaluate-planner --tasks "$TASKS" --problems 2 --seed 10000 --decoding state \
  --adapter default --out "$OUT" --append
$SGDT evaluate-planner --tasks "$TASKS" --problems 1 --seed 10000 --decoding grammar \
  --adapter default --out "$OUT" --append
$SGDT evaluate-planner --tasks "$TASKS" --problems 2 --seed 10000 --decoding free,state \
  --adapter none --out "$OUT" --append
