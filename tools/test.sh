#!/usr/bin/env bash
# Install what is needed, then run the whole test suite (fixed-seed hypothesis profile "ci").
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-env.sh
export HYPOTHESIS_PROFILE="${HYPOTHESIS_PROFILE:-ci}"
.venv/bin/python -m ruff check .
# Two xdist workers of one torch thread each use 2 cores better than one process of two threads
# (tests/conftest.py: the split); LEADER_TEST_WORKERS=0 runs everything in one process.
.venv/bin/python -m pytest -q -n "${LEADER_TEST_WORKERS:-2}" --dist loadgroup "$@"
