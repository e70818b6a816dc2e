#!/usr/bin/env bash
# Install what is needed, then run the whole test suite (fixed-seed hypothesis profile "ci").
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-env.sh
export HYPOTHESIS_PROFILE="${HYPOTHESIS_PROFILE:-ci}"
.venv/bin/python -m ruff check .
.venv/bin/python -m pytest -q "$@"
