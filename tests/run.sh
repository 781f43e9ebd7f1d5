#!/usr/bin/env bash
# Installs what the test suite needs on a fresh Debian machine and runs it.
# System: libosmesa6 for headless MuJoCo rendering. Python: a venv with the project and its
# [test] extra: .venv for the machine's python3, .venv-X.Y for PYTHON=pythonX.Y (any of 3.11-3.13).
# Extra pytest arguments pass through (e.g. -n 0, a test file such as tests/envs/test_reach.py, or
# a folder: tests/<part>/ tests kuka_mjx/<part>/, tests/project/ the whole project). The tests
# marked slow (learning signals, programs no other test shares, worker processes: pyproject.toml)
# are left out unless --all or a -m of your own is given; CI runs them too (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq && $SUDO apt-get install -y -qq libosmesa6 >/dev/null
fi
PY=${PYTHON:-python3}
# A pyenv shim exists for every installed version but runs only the selected one: ask it.
if ! VERSION=$("$PY" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")' 2>/dev/null); then
  echo "tests/run.sh: cannot run $PY (set PYTHON= to a Python 3.11-3.13 interpreter)" >&2
  exit 2
fi
case "$VERSION" in
  3.11 | 3.12 | 3.13) ;;
  *) echo "tests/run.sh: $PY is Python $VERSION; kuka_mjx supports 3.11-3.13 (set PYTHON=)" >&2; exit 2 ;;
esac
if [ -n "${PYTHON:-}" ]; then VENV=${VENV:-.venv-$VERSION}; else VENV=${VENV:-.venv}; fi
if [ -x "$VENV/bin/python" ] && ! "$VENV/bin/python" -c "import sys; assert f'{sys.version_info[0]}.{sys.version_info[1]}' == '$VERSION'" 2>/dev/null; then
  echo "tests/run.sh: $VENV is not a Python $VERSION venv; remove it or set VENV=" >&2
  exit 2
fi
[ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e '.[test]'
export MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa
"$VENV/bin/python" -m ruff check kuka_mjx sweeps tests train.py
# One worker per core, each test file on one worker so its module fixtures compile once;
# pass -n 0 to run in one process.
ARGS=() MARK=(-m "not slow")
for a in "$@"; do
  case "$a" in
    --all) MARK=() ;;
    -m | -m*) MARK=(); ARGS+=("$a") ;;
    *) ARGS+=("$a") ;;
  esac
done
exec "$VENV/bin/python" -m pytest -q -n auto --dist loadfile "${MARK[@]}" "${ARGS[@]}"
