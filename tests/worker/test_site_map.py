"""The living site map through the API and real workers (issue 21, items 1 and 2): every uploaded map
and finished FootSLAM walk joins its site's map as a new version, a map of another building is listed
as not merged, merge_maps merges finished maps into the site map, joins of one site run one at a time
in order (a worker dying mid-join leaves the job to another), and concurrent uploads to two sites lose
nothing. Each figure is checked against the engine computed independently in the test."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from sqlalchemy import event

from app.engine import entropy, merge
from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap
from app.engine.turbo.model import Transform, wrap_rad
from app.services import queue
from app.worker import Worker
from tests.engine.test_alignment import _corridor, _corridor_walk, _in_frame, _office, _office_walk
from tests.engine.test_merge import office_maps, transform_errors, truth
from tests.helpers import steps_csv


def _upload(client, tmap: TransitionMap, site_id: int) -> int:
    r = client.post(
        "/v1/maps",
        params={"site_id": site_id},
        content=tm.dumps(tmap),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _map(client, map_id: int) -> TransitionMap:
    return tm.loads(client.get(f"/v1/maps/{map_id}/file").content)


def _run_all(worker) -> list[int]:
    done = []
    while (job_id := worker.run_once()) is not None:
        done.append(job_id)
    return done


@pytest.fixture(scope="module")
def maps():
    return office_maps()


@pytest.fixture(scope="module")
def foreign():
    """A map of another building (a straight corridor)."""
    return TransitionMap.from_path(_corridor_walk(_corridor(3), np.random.default_rng(5)))


def test_unknown_site_and_a_site_without_a_map_are_404(client, site_id):
    r = client.get("/v1/sites/999/map")
    assert r.status_code == 404 and r.json()["detail"] == "site 999 does not exist"
    r = client.get(f"/v1/sites/{site_id}/map")
    assert r.status_code == 404 and f"site {site_id} has no map yet" in r.json()["detail"]
    assert client.get("/v1/sites/999/map/versions").status_code == 404
    page = client.get(f"/v1/sites/{site_id}/map/versions").json()
    assert page["total"] == 0 and page["items"] == []


def _statements(engine, fn) -> int:
    """How many SQL statements ``fn()`` sends through ``engine``."""
    seen = []

    def count(*_args):
        seen.append(1)

    event.listen(engine, "before_cursor_execute", count)
    try:
        fn()
    finally:
        event.remove(engine, "before_cursor_execute", count)
    return len(seen)


def test_each_uploaded_map_makes_a_version_and_a_foreign_map_is_not_merged(
    client, worker, site_id, maps, foreign, engine
):
    """Four maps of one office in four frames, uploaded one by one (automatic joining): versions 1-4;
    each version's figures are the engine's of the merge computed here; the transforms into the site
    frame (the first map's, the building's here) are within 1 m and 3 deg of the truth. Then a map of
    another building is listed as not merged and the site map does not change."""
    ids, expected, scores = [], None, []
    for k, tmap in enumerate(maps):
        ids.append(_upload(client, tmap, site_id))
        _run_all(worker)
        # the engine's own merge of this map into the previous version, its limit set by the scores
        if expected is None:
            expected = tmap
        else:
            out = merge.merge_maps(
                [merge.Contribution(tmap)], base=expected, base_contributions=k, base_scores=scores
            )
            assert out.outcomes[0].merged
            expected = out.merged
            scores.append(out.outcomes[0].per_shared_hex_bits)
        current = client.get(f"/v1/sites/{site_id}/map").json()
        assert current["version"] == k + 1
        stored = _map(client, current["map_id"])
        assert stored.equals(expected)
        assert current["map_entropy_bits"] == pytest.approx(float(entropy.map_entropy(expected)), rel=1e-12)
        assert current["step_entropy_rate_bits"] == pytest.approx(
            float(entropy.step_entropy_rate(expected)), rel=1e-12
        )
    assert client.get(f"/v1/sites/{site_id}").json()["map_joining"] == "automatic"
    current = client.get(f"/v1/sites/{site_id}/map").json()
    assert current["map_id"] != ids[0] and current["hexes"] == expected.n_hexes
    by_map = {c["map_id"]: c for c in current["contributions"]}
    assert sorted(by_map) == sorted(ids)
    for k, map_id in enumerate(ids):
        c = by_map[map_id]
        assert c["status"] == "merged" and c["version"] == k + 1 and c["kind"] == "map"
        # the founder was not aligned; the others' scores are the engine's (they set the next limits)
        assert c["alignment_bits_per_hex"] == (None if k == 0 else pytest.approx(scores[k - 1], rel=1e-12))
        found = Transform(**c["transform"])
        rot_err, pos_err = transform_errors(found, truth(k), maps[k])
        assert rot_err < 3.0 and pos_err < 1.0, (k, rot_err, pos_err)
    versions = client.get(f"/v1/sites/{site_id}/map/versions").json()["items"]
    assert [v["version"] for v in versions] == [1, 2, 3, 4]
    assert versions[0]["map_id"] == ids[0] and versions[0]["relative_map_entropy_bits"] is None
    for prev, v in zip(versions, versions[1:], strict=False):
        p, q = _map(client, v["map_id"]), _map(client, prev["map_id"])
        assert v["relative_map_entropy_bits"] == pytest.approx(
            float(entropy.relative_map_entropy(p, q)), rel=1e-12
        )
        assert v["change"] == "contribution_added" and len(v["added"]) == 1
    # more walking of the same building lowers the map entropy (eq. 26): each pair-of-laps adds counts
    assert versions[-1]["map_entropy_bits"] < versions[0]["map_entropy_bits"]
    # a page of versions costs the same statements for one version as for four (no query per version)
    url = f"/v1/sites/{site_id}/map/versions"
    one = _statements(engine, lambda: client.get(url, params={"limit": 1}).raise_for_status())
    four = _statements(engine, lambda: client.get(url, params={"limit": 4}).raise_for_status())
    assert one == four, (one, four)

    foreign_id = _upload(client, foreign, site_id)
    _run_all(worker)
    after = client.get(f"/v1/sites/{site_id}/map").json()
    assert after["version"] == 4 and after["map_id"] == current["map_id"]
    (left,) = client.get(f"/v1/sites/{site_id}/map/contributions", params={"status": "not_merged"}).json()[
        "items"
    ]
    assert left["map_id"] == foreign_id and "shares no area" in left["reason"] and left["version"] == 4
    limit = merge.score_limit_bits(merge.MergeParams(), scores)
    assert left["alignment_bits_per_hex"] > limit and f"up to {limit:.2f} bits" in left["reason"]
    assert client.get(f"/v1/sites/{site_id}/map/versions").json()["items"][-1]["not_merged"] == [
        {"contribution_id": left["id"], "reason": left["reason"]}
    ]
    # a version's map cannot be deleted
    r = client.delete(f"/v1/maps/{current['map_id']}")
    assert r.status_code == 409 and "version 4" in r.json()["detail"]


def test_merge_maps_joins_held_maps_into_the_site_map(client, worker, maps, foreign):
    """A manual site: its first map starts the map when asked (POST .../map/join); merge_maps over the
    site map and three more maps and a foreign one makes version 2 with the three, ordered by map
    entropy, within 1 m and 3 deg of the truth, the foreign one listed with its reason; its figures are
    the engine's merge of the same maps."""
    site = client.post("/v1/sites", json={"name": "manual", "map_joining": "manual"}).json()["id"]
    ids = [_upload(client, maps[0], site)]
    assert _run_all(worker) == []  # manual: held, no join job
    held = client.get(f"/v1/sites/{site}/map/contributions", params={"status": "held"}).json()
    assert held["total"] == 1 and held["items"][0]["map_id"] == ids[0]
    r = client.post(f"/v1/sites/{site}/map/join")
    assert r.status_code == 200 and r.json()["contribution_ids"] == [held["items"][0]["id"]]
    _run_all(worker)  # the first contribution starts the map: version 1 is map 0 itself
    v1 = client.get(f"/v1/sites/{site}/map").json()
    assert v1["version"] == 1 and v1["map_id"] == ids[0]
    ids += [_upload(client, m, site) for m in maps[1:]]
    foreign_id = _upload(client, foreign, site)
    assert _run_all(worker) == []
    assert client.get(f"/v1/sites/{site}/map/contributions", params={"status": "held"}).json()["total"] == 4
    body = {"kind": "merge_maps", "map_ids": [ids[0], *ids[1:], foreign_id]}
    r = client.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    worker.run_once()
    job = client.get(f"/v1/jobs/{r.json()['id']}").json()
    assert job["status"] == "succeeded", job
    res = job["result"]
    assert res["site_map_version"] == 2 and res["frame_map_id"] == ids[0]
    expected = merge.merge_maps([merge.Contribution(m) for m in [*maps[1:], foreign]], base=maps[0])
    assert res["order"] == [[*ids[1:], foreign_id][k] for k in expected.order]
    current = client.get(f"/v1/sites/{site}/map").json()
    assert current["version"] == 2 and current["map_id"] == res["maps"]["merged"]
    assert _map(client, current["map_id"]).equals(expected.merged)
    assert current["map_entropy_bits"] == pytest.approx(
        float(entropy.map_entropy(expected.merged)), rel=1e-12
    )
    by_map = {c["map_id"]: c for c in current["contributions"]}
    assert sorted(by_map) == sorted(ids)
    for k, map_id in enumerate(ids):
        rot_err, pos_err = transform_errors(Transform(**by_map[map_id]["transform"]), truth(k), maps[k])
        assert rot_err < 3.0 and pos_err < 1.0, (k, rot_err, pos_err)
    version = client.get(f"/v1/sites/{site}/map/versions").json()["items"][1]
    assert version["change"] == "maps_merged" and sorted(version["added"]) == sorted(
        by_map[m]["id"] for m in ids[1:]
    )
    assert version["relative_map_entropy_bits"] == pytest.approx(
        float(entropy.relative_map_entropy(expected.merged, maps[0])), rel=1e-12
    )
    (left,) = version["not_merged"]
    foreign_c = client.get(f"/v1/sites/{site}/map/contributions", params={"status": "not_merged"}).json()
    assert foreign_c["items"][0]["map_id"] == foreign_id and "shares no area" in left["reason"]
    assert client.get(f"/v1/sites/{site}/map/contributions", params={"status": "held"}).json()["total"] == 0
    # the site map in a list again with a map already in it: refused, saying which
    r = client.post("/v1/jobs", json={"kind": "merge_maps", "map_ids": [current["map_id"], ids[1]]})
    assert r.status_code == 422 and f"map {ids[1]}" in r.json()["detail"] and "already" in r.json()["detail"]


def test_merge_maps_without_the_site_map_makes_a_map_and_checks_its_input(client, worker, site_id, maps):
    a, b = (_upload(client, m, site_id) for m in maps[:2])
    other = client.post("/v1/sites", json={"name": "other", "map_joining": "manual"}).json()["id"]
    c = _upload(client, maps[2], other)
    for body, code, words in (
        ({"map_ids": [a, 999]}, 404, "map 999 does not exist"),
        ({"map_ids": [a, c]}, 422, "different sites"),
        ({"map_ids": [a, a]}, 422, "more than once"),
        ({"map_ids": [a]}, 422, ""),
        ({"map_ids": [a, b], "params": {"rotation_step_deg": 0}}, 422, "params.rotation_step_deg"),
    ):
        r = client.post("/v1/jobs", json={"kind": "merge_maps", **body})
        assert r.status_code == code and words in str(r.json()), (body, r.text)
    empty = _upload(client, TransitionMap.empty(), site_id)
    r = client.post("/v1/jobs", json={"kind": "merge_maps", "map_ids": [a, empty]})
    assert r.status_code == 422 and "no hexagons" in r.json()["detail"]
    # two maps of a manual site with no map yet: its first version, in the lower-entropy one's frame
    d, e = (_upload(client, m, other) for m in maps[2:])
    r = client.post("/v1/jobs", json={"kind": "merge_maps", "map_ids": [d, e]})
    assert r.status_code == 202, r.text
    refused = client.delete(f"/v1/maps/{e}")  # read by the queued merge: 409 naming it
    assert refused.status_code == 409 and str(r.json()["id"]) in refused.json()["detail"]
    _run_all(worker)
    job = client.get(f"/v1/jobs/{r.json()['id']}").json()
    res = job["result"]
    assert job["status"] == "succeeded" and res["site_map_version"] == 1
    expected = merge.merge_maps([merge.Contribution(maps[2]), merge.Contribution(maps[3])])
    assert _map(client, res["maps"]["merged"]).equals(expected.merged)
    assert res["figures"]["map_entropy_bits"] == pytest.approx(float(entropy.map_entropy(expected.merged)))
    assert client.get(f"/v1/maps/{res['maps']['merged']}").json()["role"] == "site_map"
    (version,) = client.get(f"/v1/sites/{other}/map/versions").json()["items"]
    assert version["map_id"] == res["maps"]["merged"] and version["change"] == "maps_merged"
    merged_ids = {c["map_id"] for c in client.get(f"/v1/sites/{other}/map").json()["contributions"]}
    assert merged_ids == {d, e}
    held = client.get(f"/v1/sites/{other}/map/contributions", params={"status": "held"}).json()
    assert held["total"] == 1 and held["items"][0]["map_id"] == c  # not listed: still held


def test_a_finished_footslam_walk_joins_with_its_path(client, worker, site_id, maps):
    """A FootSLAM job of a walk of the office: its accumulated map joins the site map, aligned by its
    best path (no re-discretisation), within 1 m and 3 deg of where the walk started."""
    _upload(client, maps[0], site_id)
    _run_all(worker)
    # a lap from the building's origin, recorded in a frame turned by 0.7 rad: its start is the origin
    xy = _in_frame(_office_walk(_office(0), np.random.default_rng(31), noise_m=0.0), 0.7, (0.0, 0.0))
    csv = steps_csv(np.diff(xy, axis=0))
    r = client.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)})
    assert r.status_code == 201, r.text
    params = {"n_particles": 200}
    job = client.post(
        "/v1/jobs", json={"kind": "footslam", "walk_id": r.json()["id"], "params": params, "seed": 1}
    ).json()
    _run_all(worker)
    fs = client.get(f"/v1/jobs/{job['id']}").json()
    assert fs["status"] == "succeeded", fs
    current = client.get(f"/v1/sites/{site_id}/map").json()
    assert current["version"] == 2
    c = next(c for c in current["contributions"] if c["kind"] == "walk")
    assert c["map_id"] == fs["result"]["maps"]["accumulated"] and c["source_job_id"] == job["id"]
    rot_err, pos_err = transform_errors(
        Transform(**c["transform"]), Transform(0.7), _map(client, c["map_id"])
    )
    assert rot_err < 3.0 and pos_err < 1.0, (rot_err, pos_err)
    # localised before it joined: FootSLAM with the site map as prior from that alignment (one run);
    # its path is in the site frame (the building's here) and the version is the site map plus its map
    join = client.get(f"/v1/jobs/{c['join_job_id']}").json()
    assert join["result"]["localized"]["end_spread_m"] < 2.0
    path = client.get(f"/v1/jobs/{c['join_job_id']}/path").json()
    truth = _office_walk(_office(0), np.random.default_rng(31), noise_m=0.0)
    err = np.hypot(np.array(path["x_m"]) - truth[:, 0], np.array(path["y_m"]) - truth[:, 1])
    assert err.mean() < 0.4 and err.max() < 1.0, (err.mean(), err.max())  # measured 0.14 / 0.35 m
    # the version is the first map plus the localised run's map: every count of the first map is in it
    version_map = _map(client, current["map_id"])
    rows = version_map.lookup(maps[0].qr)
    assert (rows >= 0).all() and (version_map.counts[rows] >= maps[0].counts - 1e-9).all()


def test_joins_of_a_site_wait_for_each_other_and_a_dead_workers_join_is_finished(
    client, worker, session_factory, settings, site_id, maps
):
    """Join 1 claimed by a worker that dies: join 2 of the same site is not runnable meanwhile (nor
    claimed by another worker); once join 1's lease expires another worker finishes it (version 1),
    then join 2 (version 2); the dead worker's late result is refused by the lease fence."""
    a, b = _upload(client, maps[0], site_id), _upload(client, maps[1], site_id)
    with session_factory() as session:
        claim = queue.claim_next(session, "dead-worker", lease_s=1.0)
    assert claim is not None
    dead_job, token = claim
    assert client.get(f"/v1/jobs/{dead_job}").json()["inputs"]["contribution_id"] >= 1
    assert worker.run_once() is None  # join 2 waits for join 1 of its site
    time.sleep(1.2)
    assert worker.run_once() == dead_job  # re-claimed after the lease expired, attempt 2
    assert client.get(f"/v1/jobs/{dead_job}").json()["attempts"] == 2
    assert client.get(f"/v1/sites/{site_id}/map").json()["version"] == 1
    with session_factory() as session:  # the dead worker comes back: its result is dropped
        assert queue.finish_succeeded(session, dead_job, token, lambda s: {"late": True}) is None
    assert worker.run_once() is not None
    versions = client.get(f"/v1/sites/{site_id}/map/versions").json()["items"]
    assert [(v["version"], v["map_id"] == a) for v in versions] == [(1, True), (2, False)]
    contributions = client.get(f"/v1/sites/{site_id}/map/contributions").json()["items"]
    assert [(c["map_id"], c["status"], c["version"]) for c in contributions] == [
        (a, "merged", 1),
        (b, "merged", 2),
    ]


def test_concurrent_uploads_to_two_sites_lose_nothing(app, client, session_factory, settings, maps, foreign):
    """8 clients upload maps to 2 sites at once (3 of the office and a foreign one each) while 3 workers
    run: every contribution is in exactly one version or listed as not merged; each site's versions
    are 1..n with one contribution added each; no two joins of a site ran at once; no 5xx."""
    sites = [client.post("/v1/sites", json={"name": f"concurrent {k}"}).json()["id"] for k in range(2)]
    uploads = [(s, m) for s in sites for m in [*maps[:3], foreign]]
    codes: list[int] = []
    barrier = threading.Barrier(len(uploads))

    def upload(site: int, tmap: TransitionMap) -> None:
        barrier.wait()
        r = client.post(
            "/v1/maps",
            params={"site_id": site},
            content=tm.dumps(tmap),
            headers={"content-type": "application/json"},
        )
        codes.append(r.status_code)

    workers = [Worker(session_factory, settings, f"w{k}") for k in range(3)]
    runners = [threading.Thread(target=w.run_forever, daemon=True) for w in workers]
    for t in runners:
        t.start()
    clients = [threading.Thread(target=upload, args=u) for u in uploads]
    for t in clients:
        t.start()
    for t in clients:
        t.join()
    assert sorted(codes) == [201] * len(uploads)
    foreign_ids = {
        m["id"]
        for m in client.get("/v1/maps", params={"limit": 500}).json()["items"]
        if m["hexes"] == foreign.n_hexes
    }
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        jobs = client.get("/v1/jobs", params={"kind": "site_map_join", "limit": 200}).json()["items"]
        if len(jobs) == len(uploads) and all(j["status"] == "succeeded" for j in jobs):
            break
        time.sleep(0.2)
    for w in workers:
        w.stop.set()
    for t in runners:
        t.join()
    assert len(jobs) == len(uploads) and all(j["status"] == "succeeded" for j in jobs), jobs
    for s in sites:
        contributions = client.get(f"/v1/sites/{s}/map/contributions").json()["items"]
        versions = client.get(f"/v1/sites/{s}/map/versions").json()["items"]
        assert len(contributions) == 4
        assert [v["version"] for v in versions] == list(range(1, len(versions) + 1))
        added = [cid for v in versions for cid in v["added"]]
        listed_out = [n["contribution_id"] for v in versions for n in v["not_merged"]]
        assert len(added) == len(set(added)) == len(versions)  # one each, none twice
        assert sorted(added + listed_out) == sorted(c["id"] for c in contributions)
        for c in contributions:
            assert c["status"] in ("merged", "not_merged"), c
            assert (c["status"] == "merged") == (c["id"] in added)
        # the three office maps joined unless the foreign map came first and started the map
        office = {c["id"] for c in contributions if c["map_id"] not in foreign_ids}
        assert office <= set(added) or versions[0]["added"][0] not in office
        # the joins of the site ran one at a time: none found its version replaced under it (a
        # writer that does is retried with "joining again" as its last error)
        own = [j for j in jobs if j["site_id"] == s]
        assert all(j["attempts"] == 1 and j["error"] is None for j in own), own


def test_deleting_a_site_removes_its_map_versions_and_a_join_job_keeps_its_version(
    client, worker, site_id, maps
):
    """Deleting a join job keeps the version's map (it stays, unlinked); deleting the site removes
    its versions, contributions and their maps (204, not a foreign-key error)."""
    a, b = _upload(client, maps[0], site_id), _upload(client, maps[1], site_id)
    _upload(client, maps[2], site_id)  # its join stays queued: deleted with the site
    worker.run_once()
    worker.run_once()
    v2 = client.get(f"/v1/sites/{site_id}/map").json()
    assert v2["version"] == 2
    join_job = client.get(f"/v1/sites/{site_id}/map/contributions").json()["items"][1]["join_job_id"]
    assert client.delete(f"/v1/jobs/{join_job}").status_code == 204
    assert client.get(f"/v1/maps/{v2['map_id']}").json()["job_id"] is None  # kept, unlinked
    assert client.get(f"/v1/sites/{site_id}/map").json()["map_id"] == v2["map_id"]
    r = client.delete(f"/v1/sites/{site_id}")
    assert r.status_code == 204, r.text
    for map_id in (a, b, v2["map_id"]):
        assert client.get(f"/v1/maps/{map_id}").status_code == 404
    assert client.get(f"/v1/sites/{site_id}/map").status_code == 404
    # a site whose version map is still its join job's
    other = client.post("/v1/sites", json={"name": "to delete"}).json()["id"]
    for m in maps[:2]:
        _upload(client, m, other)
    _run_all(worker)
    made = client.get(f"/v1/sites/{other}/map").json()["map_id"]
    assert client.get(f"/v1/maps/{made}").json()["job_id"] is not None
    assert client.delete(f"/v1/sites/{other}").status_code == 204
    assert client.get(f"/v1/maps/{made}").status_code == 404


def test_a_rebuild_merges_every_contribution_afresh(client, worker, site_id, maps, foreign):
    """A map of another building came first and started the site map, so three office maps were left
    out. The rebuild (POST .../map/rebuild) merges all four afresh: the office maps merge, in the
    frame of the lowest-entropy one (the first contribution is not merged again), within 1 m and
    3 deg of the truth relative to it; the corridor is listed as not merged; the version's figures are
    the engine's merge of the same four maps. (Maps 1-3: with maps 0-2 the map-to-map alignment puts
    map 0 turned by 180 deg, the office's near symmetry; see the report of issue 21.)"""
    office = [1, 2, 3]
    assert client.post("/v1/sites/999/map/rebuild").status_code == 404
    r = client.post(f"/v1/sites/{site_id}/map/rebuild")
    assert r.status_code == 404 and "no map yet" in r.json()["detail"]
    ids = [_upload(client, foreign, site_id)] + [_upload(client, maps[k], site_id) for k in office]
    _run_all(worker)
    v1 = client.get(f"/v1/sites/{site_id}/map").json()
    assert v1["version"] == 1 and v1["map_id"] == ids[0]
    out = client.get(f"/v1/sites/{site_id}/map/contributions", params={"status": "not_merged"}).json()
    assert out["total"] == 3
    r = client.post(f"/v1/sites/{site_id}/map/rebuild", json={"params": {"rotation_step_deg": 0}})
    assert r.status_code == 422 and "params.rotation_step_deg" in r.text
    r = client.post(f"/v1/sites/{site_id}/map/rebuild")
    assert r.status_code == 202, r.text
    _run_all(worker)
    job = client.get(f"/v1/jobs/{r.json()['id']}").json()
    assert job["status"] == "succeeded", job
    engine = merge.merge_maps([merge.Contribution(m) for m in [foreign, *(maps[k] for k in office)]])
    assert not engine.outcomes[0].merged and sorted(engine.order) == [1, 2, 3]
    current = client.get(f"/v1/sites/{site_id}/map").json()
    assert current["version"] == 2 and _map(client, current["map_id"]).equals(engine.merged)
    assert current["map_entropy_bits"] == pytest.approx(float(entropy.map_entropy(engine.merged)), rel=1e-12)
    version = client.get(f"/v1/sites/{site_id}/map/versions").json()["items"][1]
    assert version["change"] == "rebuild" and len(version["added"]) == 3
    assert version["not_merged"][0]["reason"].startswith("shares no area")
    founder = office[engine.order[0] - 1]  # index into maps
    by_map = {c["map_id"]: c for c in current["contributions"]}
    assert sorted(by_map) == sorted(ids[1:])
    for j, k in enumerate(office):
        true = truth(founder).inverse().compose(truth(k))
        rot_err, pos_err = transform_errors(Transform(**by_map[ids[j + 1]]["transform"]), true, maps[k])
        assert rot_err < 3.0 and pos_err < 1.0, (k, rot_err, pos_err)
    # a second rebuild keeps the site frame (now the founder's): the same transforms, version 3
    r = client.post(f"/v1/sites/{site_id}/map/rebuild")
    _run_all(worker)
    again = client.get(f"/v1/sites/{site_id}/map").json()
    assert again["version"] == 3 and _map(client, again["map_id"]).equals(engine.merged)
    assert client.get(f"/v1/jobs/{r.json()['id']}").json()["result"]["frame"].startswith("kept")
    for c in again["contributions"]:
        before, now = by_map[c["map_id"]]["transform"], c["transform"]
        assert float(wrap_rad(now["rotation_rad"] - before["rotation_rad"])) == pytest.approx(0.0, abs=1e-9)
        assert (now["tx_m"], now["ty_m"]) == pytest.approx((before["tx_m"], before["ty_m"]), abs=1e-9)
    assert (
        client.get(f"/v1/sites/{site_id}/map/versions").json()["items"][2]["relative_map_entropy_bits"] == 0.0
    )


def test_a_contribution_whose_join_was_cancelled_is_failed_and_joins_again(client, worker, site_id, maps):
    """Cancelling a queued join leaves its contribution listed as failed (not lost, not pending);
    POST .../map/join queues it again and it joins."""
    a = _upload(client, maps[0], site_id)
    (c,) = client.get(f"/v1/sites/{site_id}/map/contributions").json()["items"]
    assert c["status"] == "pending" and c["map_id"] == a
    assert client.post(f"/v1/jobs/{c['join_job_id']}/cancel").status_code == 200
    (c,) = client.get(f"/v1/sites/{site_id}/map/contributions", params={"status": "failed"}).json()["items"]
    assert f"its join job {c['join_job_id']} cancelled" in c["reason"]
    assert client.get(f"/v1/sites/{site_id}/map").status_code == 404
    r = client.post(f"/v1/sites/{site_id}/map/join")
    assert r.json()["contribution_ids"] == [c["id"]]
    _run_all(worker)
    now = client.get(f"/v1/sites/{site_id}/map").json()
    assert now["version"] == 1 and now["map_id"] == a and now["contributions"][0]["status"] == "merged"
    assert client.post(f"/v1/sites/{site_id}/map/join").json()["contribution_ids"] == []


def test_contributions_by_status_failed_and_pending_page_and_count_only_their_own(client, site_id, maps):
    """?status=failed lists (and counts) only the contributions whose join job failed or was cancelled,
    ?status=pending only those still waiting for theirs (it listed the failed ones too, and the failed
    page's total counted every pending one)."""
    for m in maps[:3]:
        _upload(client, m, site_id)
    items = client.get(f"/v1/sites/{site_id}/map/contributions").json()["items"]
    for c in items[:2]:
        assert client.post(f"/v1/jobs/{c['join_job_id']}/cancel").status_code == 200
    url = f"/v1/sites/{site_id}/map/contributions"
    failed = client.get(url, params={"status": "failed"}).json()
    assert failed["total"] == 2 and [c["id"] for c in failed["items"]] == [c["id"] for c in items[:2]]
    assert all(c["status"] == "failed" for c in failed["items"])
    page = client.get(url, params={"status": "failed", "limit": 1, "offset": 1}).json()
    assert page["total"] == 2 and [c["id"] for c in page["items"]] == [items[1]["id"]]
    pending = client.get(url, params={"status": "pending"}).json()
    assert pending["total"] == 1 and [(c["id"], c["status"]) for c in pending["items"]] == [
        (items[2]["id"], "pending")
    ]
    assert client.get(url).json()["total"] == 3
