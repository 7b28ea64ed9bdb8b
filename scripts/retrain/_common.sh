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
