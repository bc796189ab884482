"""Issue 21 item 1, short: clients uploading walks and maps to two sites at once against a real `feetslam
serve` and three `feetslam worker` processes, on SQLite and on PostgreSQL (bench/site_map_load.py;
the 60 s, 16-client figures come from the bench). After the queue drains, every accepted contribution
is in exactly one version or listed as not merged with its reason, nothing is lost, no response was a
5xx, each site's versions are 1..n with one contribution added each, and each version's map is the
previous version's plus the added map moved by its recorded transform (a walk localised before it
joined: plus its localised map)."""

from __future__ import annotations

import pytest

from bench.site_map_load import run

#: a join takes 2-6 s of CPU (a walk's, by its path, several times a map's); on the shared 2-core machine
#: at load 10 the workers get a fifth of a core each, and 8 contributions then took 130 s to drain
pytestmark = pytest.mark.timeout(600)


def test_clients_uploading_to_two_sites_lose_no_contribution(db_url):
    r = run(
        db_url,
        duration_s=10.0,
        clients=4,
        workers=3,
        upload_interval_s=5.0,
        walk_fraction=0.0,  # one walk: client 0's first upload
        drain_timeout_s=400.0,
    )
    summary = {k: v for k, v in r.items() if k not in ("by_request", "sites")}
    assert r["status_5xx"] == 0 and r["unexpected"] == 0 and r["inconsistent_reads"] == 0, summary
    assert r["jobs_still_active"] == 0, summary
    assert r["lost"] == 0 and r["n_problems"] == 0 and r["replay_mismatches"] == 0, summary
    assert r["footslam_failed"] == 0 and r["worker_tracebacks"] == 0 and not r["server_traceback"], summary
    assert r["accepted_maps"] >= 4 and r["accepted_footslam_jobs"] >= 1, summary
    # every accepted contribution is merged (in one version) or not merged with its reason
    assert r["merged"] + r["not_merged"] == r["accepted_contributions"], summary
    assert r["versions"] == r["merged"] and set(r["sites"]) == {"1", "2"}, r["sites"]
    for site in r["sites"].values():
        assert site["versions"] >= 1 and site["join_jobs"] == site["contributions"], site
        assert site["joins_retried"] == 0, site  # one at a time per site: no join found its version gone
    assert sum(r["by_request"].values()) == r["requests"] > 20
