#!/usr/bin/env bash
# The whole test suite. Installs the Python deps into .venv and node-ar-drone (the real npm
# package, a test peer) into .peers/node when Node.js is present.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
if command -v npm >/dev/null 2>&1 && [ ! -f .peers/node/node_modules/ar-drone/package.json ]; then
  mkdir -p .peers/node
  npm install --silent --no-audit --no-fund --prefix .peers/node ar-drone@0.3.3 >/dev/null
fi
exec python -m pytest -q "$@"
