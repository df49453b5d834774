#!/usr/bin/env bash
# Creates ./.venv with Python 3.12 and installs the locked stack (requirements.lock) with uv.
# Idempotent: a second run only checks that the venv matches the lock (about a second).
set -euo pipefail
cd "$(dirname "$0")/.."

# .python-version (3.12.1) makes pyenv's python3 resolve to 3.12 inside the repo.
PY=$(python3 -c 'import sys; print(sys.executable)')
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 12))'; then
  echo "setup: Python >= 3.12 is required, but python3 is $("$PY" --version 2>&1)." >&2
  echo "       Install 3.12 (e.g. 'pyenv install 3.12.1'); .python-version selects it." >&2
  exit 1
fi

UV_VERSION=0.13.14
BOOT=.cache/bootstrap
if [ ! -x "$BOOT/bin/uv" ]; then
  "$PY" -m pip install --quiet --disable-pip-version-check --target "$BOOT" "uv==$UV_VERSION"
fi
UV="$BOOT/bin/uv"

[ -x .venv/bin/python ] || "$UV" venv --quiet --python "$PY" .venv
"$UV" pip sync --quiet --python .venv/bin/python --compile-bytecode requirements.lock
"$UV" pip install --quiet --python .venv/bin/python --no-deps --compile-bytecode -e .
