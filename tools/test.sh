#!/usr/bin/env bash
# Set up a virtual environment from the project's own files and run the whole test suite.
# torch is pinned to 2.13.0: on the project's machines a CPU wheel (2.13.0+cpu, in the local wheel folder); an
# unpinned torch pulls a CUDA build of several GB. Elsewhere, install the CPU build first (README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q "torch==2.13.0"
"$VENV/bin/python" -m pip install -q -e ".[dev,learn]"
"$VENV/bin/ruff" check .
python_tools="$VENV/bin/python"
"$python_tools" tools/make_urdf.py --check || { echo "urdf/mini_cheetah.urdf is stale: run python tools/make_urdf.py"; exit 1; }
set +e
"$VENV/bin/python" -m pytest -q "$@"
status=$?
set -e
if [ "$status" -eq 5 ]; then
  echo "pytest collected no tests: that is a failure"
  exit 1
fi
exit "$status"
