#!/usr/bin/env bash
# The README's test command: set up (idempotent), then run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh --tests
exec .venv/bin/python -m pytest tests "$@"
