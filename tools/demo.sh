#!/usr/bin/env bash
# Install what is needed, then run the main job: the CPU demo (synthetic NCLT-format data ->
# training of the tiny LEADER network -> evaluation, normal and yaw-perturbed -> report).
# Extra arguments go to `leader demo` (e.g. --out DIR --epochs N).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-env.sh
.venv/bin/leader demo "$@"
