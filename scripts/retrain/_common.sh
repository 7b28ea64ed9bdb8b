# Sourced by the GCDT retrain scripts: they run from the repository root, with the CLI and the
# interpreter named by SGDT and PYTHON (default: the repository's .venv) and the expert's
# perturbations of every recipe (sgdt.eval.reproduce.PERTURB, printed as collect options).
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
SGDT="${SGDT:-.venv/bin/sgdt}"
PYTHON="${PYTHON:-.venv/bin/python}"
PERTURB=$("$PYTHON" -c "from sgdt.eval.reproduce import perturb_flags; print(perturb_flags())")

# The default's sandwich data: 150 episodes of ITEMS items from SEED, into $DATA/sandwich-ITEMS
collect_sandwich() {
  $SGDT collect sandwich --items "$1" --episodes 150 --seed "$2" $PERTURB --obs paper \
    --out "$DATA/sandwich-$1"
}

# `sgdt collect` with the given arguments into the dataset folder $1, unless a finished dataset
# is there (a folder left half-written by an interruption is collected again)
collect_once() {
  local data="$1"
  shift
  if [ ! -f "$data/sgdt-dataset.json" ]; then
    rm -rf "$data"
    $SGDT collect "$@" --out "$data"
  fi
}

# `sgdt train DATA... --out OUT --seed 0 ARGS...` as `train_resumable OUT DATA... -- ARGS...`,
# resuming a run that was cut short in OUT; the optimizer state (only --resume reads it) goes
# once the run is done
train_resumable() {
  local out="$1" resume="" data=()
  shift
  while [ "$#" -gt 0 ] && [ "$1" != "--" ]; do data+=("$1"); shift; done
  [ "$#" -gt 0 ] && shift  # the --
  if [ -f "$out/training.json" ] && [ -f "$out/optimizer.safetensors" ]; then resume=--resume; fi
  $SGDT train "${data[@]}" --out "$out" --seed 0 "$@" $resume
  rm -f "$out/optimizer.safetensors"
}
