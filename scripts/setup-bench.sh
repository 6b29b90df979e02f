#!/usr/bin/env bash
# The peer for benchmarks/memory_bench.py: Chroma in its own venv (it pulls ~60 packages that the
# project itself does not need). Usage: bash scripts/setup-bench.sh && .venv/bin/python
# benchmarks/memory_bench.py --chroma-venv .venv-chroma
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
[ -x .venv-chroma/bin/python ] || "$PYTHON" -m venv .venv-chroma
.venv-chroma/bin/python -m pip install --quiet chromadb==1.5.9
