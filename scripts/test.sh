#!/usr/bin/env bash
# Install passive-vf with its test extra into .venv, then lint, type-check and test.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
python -m pip install --quiet -e '.[test]'
echo "== ruff"; ruff check .; ruff format --check .
echo "== mypy"; mypy
echo "== pytest"; OPENBLAS_NUM_THREADS=${OPENBLAS_NUM_THREADS:-1} python -m pytest -q "$@"
