#!/usr/bin/env bash
# Install passive-vf into .venv and run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
. .venv/bin/activate
python -m pip install --quiet --upgrade pip
python -m pip install --quiet -e .
exec pvf experiment geometry-adaptation --out runs "$@"
