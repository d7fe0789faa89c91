#!/usr/bin/env bash
# The README's main-job command: set up (idempotent), then run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
exec .venv/bin/tendril experiment planar --features scenarios/features/planar-paper.json --out results/planar "$@"
