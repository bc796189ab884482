#!/usr/bin/env bash
# Sets up the service on a fresh machine and starts it: SQLite under ./var, one embedded worker.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/pip install -q -e .
exec .venv/bin/feetslam serve "$@"
