#!/usr/bin/env bash
# The main job on a fresh machine: a virtual environment, the wheel, the training extras, then
# training/main_job.py (PPO with the adaptive filter, PPO without it, evaluation of both and the
# baselines under every filter mode). Extra arguments go to main_job.py.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${SAFEMERGE_VENV:-.venv}"
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
# shellcheck disable=SC1091
. "$VENV/bin/activate"
python -m pip install -q --upgrade pip maturin
rm -rf target/wheels
maturin build --release -q -o target/wheels
python -m pip install -q --force-reinstall --no-deps "$(ls target/wheels/safemerge-*.whl)"
python -m pip install -q "$(ls target/wheels/safemerge-*.whl)[train]"
python -m training.main_job "$@"
