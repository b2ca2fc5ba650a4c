#!/usr/bin/env bash
# Set up kgn-viz in ./.venv (idempotent). With --test, also install the test and cluster extras and
# Debian's chromium for the browser tests (needs root or sudo; never downloads a browser build).
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# torch is pinned to the CPU build that lies on this machine's disk: an open range fetches CUDA.
.venv/bin/python -m pip install -q "torch==2.13.0"

if [ "${1:-}" = "--test" ]; then
  # The Ray backend's tests run a real local Ray, so CI installs the cluster extra too.
  .venv/bin/python -m pip install -q -e ".[test,cluster]"
  if [ ! -x /usr/bin/chromium ]; then
    SUDO=""; [ "$(id -u)" = 0 ] || SUDO=sudo
    $SUDO apt-get update -q
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q chromium
  fi
else
  .venv/bin/python -m pip install -q -e .
fi
echo "kgn-viz is set up in .venv"
