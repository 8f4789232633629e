#!/usr/bin/env bash
# Sets up everything bsel needs on a fresh Debian machine: a virtual environment in .venv with the CPU build of
# torch first (torch==2.13.0; a looser pin would pull a multi-GB CUDA build), the project and its test extras,
# and, when run as root, the Debian packages the browser test needs (chromium, chromium-driver).
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3.11 -m venv .venv 2>/dev/null || python3 -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
python -m pip install -q torch==2.13.0
python -m pip install -q -e ".[test,bacnet]"
if [ "${BSEL_SKIP_APT:-0}" != "1" ] && ! command -v chromium >/dev/null 2>&1; then
  if [ "$(id -u)" = "0" ]; then
    apt-get update -q >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium chromium-driver >/dev/null
  else
    echo "note: install Debian chromium + chromium-driver (sudo apt-get install chromium chromium-driver) for the browser test" >&2
  fi
fi
echo "bsel set up in .venv"
