#!/usr/bin/env bash
# The whole test suite. Installs the Python deps into .venv, node-ar-drone (the real npm package,
# a test peer) into .peers/node when Node.js is present, and Debian's Chromium for browser tests.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
if command -v npm >/dev/null 2>&1 && [ ! -f .peers/node/node_modules/ar-drone/package.json ]; then
  mkdir -p .peers/node
  npm install --silent --no-audit --no-fund --prefix .peers/node ar-drone@0.3.3 >/dev/null
fi
# The console's browser tests drive Debian's headless Chromium through its own chromedriver (no
# download at run time); installed when we may (root with apt), else those tests skip and say why.
if ! command -v chromedriver >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing chromium and chromium-driver for the browser tests" >&2
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver; } \
    > .venv/apt.log 2>&1 || echo "could not install chromium (see .venv/apt.log); browser tests will skip" >&2
fi
exec python -m pytest -q "$@"
