#!/usr/bin/env bash
# Install what is needed, then run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup-env.sh
.venv/bin/leader info
