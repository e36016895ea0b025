#!/usr/bin/env bash
# Set up a virtual environment and solve one drop: 90 deg nose down, 0.5 s, Ipopt.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e .
"$VENV/bin/python" -m cheetah_ocp.solve --pitch "${PITCH_DEG:-90}" "$@"
