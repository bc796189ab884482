"""The site scope of the use cases (app/services/scope.py): without a principal they see nothing and may
do nothing only a global key may do; the internal scope (workers, the CLI) sees every site; a site key's
principal sees its own site only."""

from __future__ import annotations

import pytest

from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap
from app.services import jobs, keys, maps, scope, sites, walks
from app.services.errors import ForbiddenError, NotFoundError
from app.services.scope import Principal

WALK_CSV = b"dx_m,dy_m\n0.5,0.1\n0.5,0.0\n"


@pytest.fixture
def rows(client):
    """Two sites, each with a walk, a map and a transform_map job on that map, and a map of no site
    (made through the API by the global admin); their ids."""
    out: dict = {"sites": [], "walks": [], "maps": [], "jobs": []}
    ctype = {"content-type": "application/json"}
    for name in ("A", "B"):
        site = client.post("/v1/sites", json={"name": name}).json()["id"]
        walk = client.post("/v1/walks", data={"site_id": site}, files={"file": ("w.csv", WALK_CSV)})
        m = client.post(f"/v1/maps?site_id={site}", content=tm.dumps(TransitionMap.empty()), headers=ctype)
        job = client.post("/v1/jobs", json={"kind": "transform_map", "map_id": m.json()["id"]})
        assert walk.status_code == 201 and m.status_code == 201 and job.status_code == 202, job.text
        out["sites"].append(site)
        out["walks"].append(walk.json()["id"])
        out["maps"].append(m.json()["id"])
        out["jobs"].append(job.json()["id"])
    loose = client.post("/v1/maps", content=tm.dumps(TransitionMap.empty()), headers=ctype)
    assert loose.status_code == 201 and loose.json()["site_id"] is None
    out["loose_map"] = loose.json()["id"]
    return out


def test_without_a_principal_a_use_case_sees_nothing(rows, session_factory):
    assert scope.current() is None
    site, walk, map_id, job = rows["sites"][0], rows["walks"][0], rows["maps"][0], rows["jobs"][0]
    with session_factory() as s:
        assert sites.list_sites(s, 50, 0) == ([], 0)
        assert walks.list_walks(s, 50, 0) == ([], 0)
        assert maps.list_maps(s, 50, 0) == ([], 0)
        assert jobs.list_jobs(s, 50, 0) == ([], 0)
        assert keys.list_keys(s, 50, 0) == ([], 0)
        for call in (
            lambda: sites.get_site(s, site),
            lambda: walks.get_walk(s, walk),
            lambda: walks.walk_steps(s, walk, 10, 0),
            lambda: maps.get_map(s, map_id),
            lambda: maps.get_map(s, rows["loose_map"]),
            lambda: maps.load_map(s, map_id),
            lambda: maps.map_entropy_figures(s, map_id, "bits"),
            lambda: jobs.get_job(s, job),
            lambda: jobs.cancel_job(s, job),
            lambda: walks.delete_walk(s, walk),
            lambda: walks.create_walk(s, site, WALK_CSV, "w.csv", None),
            lambda: maps.upload_map(s, tm.dumps(TransitionMap.empty()), site),
            lambda: keys.create_key(s, site, "reader"),
        ):
            with pytest.raises(NotFoundError):
                call()
        for call in (
            lambda: sites.create_site(s, "C"),
            lambda: keys.create_key(s, None, "admin"),
            lambda: maps.upload_map(s, tm.dumps(TransitionMap.empty()), None),
        ):
            with pytest.raises(ForbiddenError):
                call()
    with scope.internal(), session_factory() as s:  # nothing was changed by the refused calls
        assert sites.list_sites(s, 50, 0)[1] == 2 and maps.list_maps(s, 50, 0)[1] == 3
        assert walks.list_walks(s, 50, 0)[1] == 2
        assert {j.status for j in jobs.list_jobs(s, 50, 0)[0]} == {"queued"}


def test_the_internal_scope_sees_every_site(rows, session_factory):
    with scope.internal() as principal, session_factory() as s:
        assert scope.current() is principal is scope.INTERNAL and scope.is_global()
        assert [x.id for x in sites.list_sites(s, 50, 0)[0]] == rows["sites"]
        assert [x.id for x in walks.list_walks(s, 50, 0)[0]] == rows["walks"]
        assert [x.id for x in maps.list_maps(s, 50, 0)[0]] == [*rows["maps"], rows["loose_map"]]
        assert [x.id for x in jobs.list_jobs(s, 50, 0)[0]] == rows["jobs"]
        for map_id in (*rows["maps"], rows["loose_map"]):
            assert maps.get_map(s, map_id).id == map_id
        assert keys.list_keys(s, 50, 0)[1] == 1  # the client's global admin key
        made = sites.create_site(s, "C")
        assert keys.create_key(s, None, "reader")[0].site_id is None
        assert keys.create_key(s, made.id, "reader")[0].site_id == made.id
    assert scope.current() is None  # the scope ends with the block


def test_a_site_principal_sees_its_own_site_only(rows, session_factory):
    a, b = rows["sites"]
    with scope.acting_as(Principal("0123456789ab", a, "admin")), session_factory() as s:
        assert [x.id for x in sites.list_sites(s, 50, 0)[0]] == [a]
        assert [x.id for x in maps.list_maps(s, 50, 0)[0]] == [rows["maps"][0]]
        assert [x.id for x in jobs.list_jobs(s, 50, 0)[0]] == [rows["jobs"][0]]
        with pytest.raises(NotFoundError):
            sites.get_site(s, b)
        with pytest.raises(NotFoundError):
            maps.get_map(s, rows["loose_map"])
        with pytest.raises(ForbiddenError):
            keys.create_key(s, None, "reader")
        with pytest.raises(ForbiddenError):
            sites.create_site(s, "C")
        assert maps.upload_map(s, tm.dumps(TransitionMap.empty()), None).site_id == a
    assert scope.current() is None
