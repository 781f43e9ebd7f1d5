#!/usr/bin/env bash
# Installs what the test suite needs on a fresh Debian / Python 3.11 machine and runs it.
# System: libosmesa6 for headless MuJoCo rendering. Python: a venv at .venv with the
# project and its [test] extra. Extra pytest arguments pass through.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq libosmesa6 >/dev/null
fi
PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null || PY=python3
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[test]'
export MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa
.venv/bin/python -m ruff check kuka_mjx sweeps tests train.py
# One worker per core, each test file on one worker so its module fixtures compile once;
# pass -n 0 to run in one process.
exec .venv/bin/python -m pytest -q -n auto --dist loadfile "$@"
