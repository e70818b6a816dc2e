#!/usr/bin/env bash
# Create or update .venv with everything leader needs. Safe to rerun; idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
# Pinned versions CI tests with (see the file's header); LEADER_UNPINNED=1 skips them.
PIN=(-c tools/constraints.txt)
[ "${LEADER_UNPINNED:-0}" = 1 ] && PIN=()

# open3d imports only with Debian's libusb-1.0-0 present.
if ! ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; then
  SUDO=""; [ "$(id -u)" = 0 ] || SUDO="sudo"
  $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null 2>&1 \
    || { $SUDO apt-get update -qq >/dev/null && $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null; }
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip

# Without a GPU prefer the local CPU build of torch; a plain requirement would pull CUDA (GBs).
if ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
  if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi -L >/dev/null 2>&1; then
    .venv/bin/python -m pip install -q "${PIN[@]}" torch
  else
    .venv/bin/python -m pip install -q torch==2.13.0 \
      || .venv/bin/python -m pip install -q "${PIN[@]}" torch \
        --index-url https://download.pytorch.org/whl/cpu
  fi
fi
.venv/bin/python -m pip install -q "${PIN[@]}" -e ".[test]"
