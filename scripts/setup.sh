#!/usr/bin/env bash
# Create .venv and install the project (every extra: service, SDK, simulator, trainer), Ray
# and the test tools. Safe to run again.
# torch is pinned (==2.13.0) in pyproject.toml so pip takes the CPU wheel, not a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -e '.[all,dev,ray]'  # every role: the suite tests them all
# The console's browser tests drive Debian's chromium, the sharding tests Debian's nginx:
# installed here when root, else a hint.
bash scripts/install-browser.sh || true
bash scripts/install-nginx.sh || true
