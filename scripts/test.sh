#!/usr/bin/env bash
# Sets up everything the test suite needs on a fresh machine and runs it.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
.venv/bin/pip install -q -e '.[dev]'
# Headless Chromium for the browser tests (Debian's package; playwright drives it).
if ! command -v chromium >/dev/null 2>&1; then
    (apt-get update -q && apt-get install -y -q chromium) >/dev/null 2>&1 \
        || echo "warning: could not install chromium; browser tests will be skipped"
fi
# A fresh PostgreSQL database for the PostgreSQL half of the API and worker tests. This script (and so
# .ci/run) requires them: without a server they fail instead of being skipped. FEETSLAM_REQUIRE_POSTGRES=0
# runs the rest anyway (plain `pytest` skips them with the reason printed).
if command -v psql >/dev/null 2>&1 && psql -h 127.0.0.1 -U postgres -d test -c 'select 1' >/dev/null 2>&1; then
    psql -h 127.0.0.1 -U postgres -d test -q -c 'DROP DATABASE IF EXISTS feetslam_test' \
        -c 'CREATE DATABASE feetslam_test' >/dev/null
    export FEETSLAM_TEST_POSTGRES_URL="${FEETSLAM_TEST_POSTGRES_URL:-postgresql+psycopg://postgres@127.0.0.1:5432/feetslam_test}"
else
    echo "warning: no PostgreSQL server answers on 127.0.0.1:5432; the PostgreSQL tests will fail" >&2
fi
export FEETSLAM_REQUIRE_POSTGRES="${FEETSLAM_REQUIRE_POSTGRES:-1}"
# The multi-host fault test (network namespaces, its own PostgreSQL instance) must run where we are root.
if [ "$(id -u)" = 0 ]; then
    export FEETSLAM_REQUIRE_NETNS="${FEETSLAM_REQUIRE_NETNS:-1}"
fi
.venv/bin/ruff check .
.venv/bin/ruff format --check .
.venv/bin/lint-imports
.venv/bin/mypy
# -m "": every layer, with the slow and system tests that plain `pytest` leaves out (pyproject's addopts).
exec .venv/bin/python -m pytest -q -m "" "$@"
