#!/usr/bin/env bash
# Creates .venv (once) and installs ddteleop with its test extra into it. Idempotent: a second run
# only checks that the install is current. Uses only PyPI.
set -euo pipefail
cd "$(dirname "$0")/.."
# PYTHON chooses the interpreter. Otherwise the distribution's own Python 3.11 is preferred where it
# exists with venv: Debian builds it with profile-guided optimisation, and the in-memory study ran
# 1.2x faster on it than on a non-PGO 3.11 build (identical results), which is what brings the full
# study under two minutes on two cores. Any Python >= 3.11 works.
if [ -z "${PYTHON:-}" ] && [ -x /usr/bin/python3.11 ] && /usr/bin/python3.11 -c "import venv, ensurepip" 2>/dev/null; then
  PY=/usr/bin/python3.11
else
  PY=${PYTHON:-python3}
fi
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.ddteleop-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  .venv/bin/python -m pip install --quiet --upgrade pip
  .venv/bin/python -m pip install --quiet -e '.[all,test]'
  touch "$stamp"
fi
