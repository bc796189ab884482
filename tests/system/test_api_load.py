"""A short run of the load test (bench/load_bench.py) on SQLite and PostgreSQL: 16 clients uploading walks
and maps and querying entropy at once against a real `feetslam serve` for a few seconds; no request may
fail and the database must hold exactly the accepted uploads. The 60 s figures come from the bench."""

from __future__ import annotations

import pytest

from bench.load_bench import run_backend

pytestmark = pytest.mark.timeout(180)


def test_sixteen_clients_at_once_lose_nothing_and_store_only_what_was_accepted(db_url):
    report = run_backend(db_url, duration_s=4.0, clients=16, max_requests=5000)
    assert report["errors"] == 0, report["first_errors"]
    assert report["stored_equal_accepted"], report
    assert report["accepted_walks"] >= 5 and report["accepted_maps"] >= 5, report
    assert sum(v["requests"] for v in report["by_request"].values()) == report["requests"] > 50
    assert all(v["requests"] > 0 for v in report["by_request"].values()), report["by_request"]
