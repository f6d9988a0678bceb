# Sourced by the Quick-start scripts: create or reuse .venv inside the checkout and install the
# project (with test extras) when pyproject.toml changed since the last install.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
PY="${PYTHON:-python3.11}"
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
STAMP=.venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)
if [ ! -f "$STAMP" ]; then
  echo "setting up .venv, a few minutes the first time (log: .venv/install.log)" >&2
  _gs_install() { .venv/bin/python -m pip install --upgrade pip && .venv/bin/python -m pip install -e ".[test]"; }
  # On a terminal pip's own lines (Collecting / Downloading / Installing) show the progress; in CI
  # or a pipe they only go to the log.
  if [ -t 2 ]; then
    _gs_install_logged() {
      _gs_install 2>&1 | tee .venv/install.log \
        | { grep --line-buffered -E '^(Collecting|Installing|Successfully)' >&2 || true; }
    }
  else
    _gs_install_logged() { _gs_install > .venv/install.log 2>&1; }
  fi
  if ! _gs_install_logged; then
    tail -n 30 .venv/install.log >&2
    echo "installing the project into .venv failed (see .venv/install.log)" >&2
    exit 1
  fi
  rm -f .venv/.installed-*
  touch "$STAMP"
fi
export PATH="$ROOT/.venv/bin:$PATH"
