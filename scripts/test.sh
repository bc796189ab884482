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
# runs the rest anyway (plain `pytest` skips them with the reason printed). A FEETSLAM_TEST_POSTGRES_URL
# set beforehand is used as it is (feetslam_test is then neither dropped nor used). Each pytest-xdist
# worker makes its own database beside it, <database>_gw0, <database>_gw1 (tests/conftest.py).
if command -v psql >/dev/null 2>&1 && psql -h 127.0.0.1 -U postgres -d test -c 'select 1' >/dev/null 2>&1; then
    if [ -z "${FEETSLAM_TEST_POSTGRES_URL:-}" ]; then
        psql -h 127.0.0.1 -U postgres -d test -q -c 'DROP DATABASE IF EXISTS feetslam_test' \
            -c 'CREATE DATABASE feetslam_test' >/dev/null
        export FEETSLAM_TEST_POSTGRES_URL=postgresql+psycopg://postgres@127.0.0.1:5432/feetslam_test
    fi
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
# OpenMP threads (numba's parallel kernels) sleep when idle instead of spinning: two test processes
# (plus the servers and workers they start) share the cores, and spinning threads took the CPU from
# the other processes (the Turbo tests took 139-177 s for 86-90 s passive; the app's own default,
# a short spin, is unchanged outside the tests).
export OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-PASSIVE}"
# -m "": every layer, with the slow and system tests that plain `pytest` leaves out (pyproject's addopts).
# -n: in FEETSLAM_TEST_PROCESSES (default 2) pytest-xdist processes, one test at a time each, in the
# collection order tests/conftest.py sets (the multi-host fault test first); the browser module is one
# group, and the tests marked exclusive run while the other processes wait.
exec .venv/bin/python -m pytest -q -m "" -n "${FEETSLAM_TEST_PROCESSES:-2}" --dist loadgroup \
    --no-loadscope-reorder "$@"
