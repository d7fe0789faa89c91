#!/usr/bin/env bash
# The README's main-job command: set up (idempotent), then start the whole system
# (`tendril up`): router, robots, learner and gateway learn a policy and serve it.
# Extra flags go to `tendril up`, e.g. --exit-after-train or --link-profile gateway.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
exec .venv/bin/tendril up "$@"
