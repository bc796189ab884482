"""Access to every endpoint, on SQLite and PostgreSQL: without a key 401; with a key of another site 404,
exactly as for an id that does not exist (or, for lists, none of the other site's rows); with too low a
role 403; with the right key the request goes through. The routes are taken from the app itself, so
an endpoint added later without an entry here fails the completeness test; GET routes of other
packages (the pages) are probed generically by their path parameters.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field

import pytest
from fastapi.routing import iter_route_contexts
from fastapi.testclient import TestClient

from app.api.auth import is_public
from tests.helpers import make_key, random_walk_steps, steps_csv

_names = itertools.count()


@dataclass
class Site:
    """One site's rows and keys, made through the API."""

    id: int
    name: str
    walk: int = 0
    spare_walk: int = 0
    map: int = 0
    map2: int = 0
    spare_map: int = 0
    job: int = 0
    queued_job: int = 0
    spare_job: int = 0
    spare_key: str = ""
    keys: dict[str, str] = field(default_factory=dict)


def _site(client, session_factory, rng, name: str) -> Site:
    site = Site(client.post("/v1/sites", json={"name": name}).json()["id"], name)
    walks = []
    for n in (30, 12):
        csv = steps_csv(random_walk_steps(rng, n))
        walks.append(
            client.post("/v1/walks", data={"site_id": site.id}, files={"file": ("w.csv", csv)}).json()["id"]
        )
    site.walk, site.spare_walk = walks
    job = {"kind": "footslam", "walk_id": site.walk, "params": {"n_particles": 20}, "seed": 1}
    site.job = client.post("/v1/jobs", json=job).json()["id"]
    site.spare_map = client.post("/v1/maps", **_map_upload(site)).json()["id"]
    spare = client.post("/v1/jobs", json={"kind": "transform_map", "map_id": site.spare_map}).json()["id"]
    site.spare_job = client.post(f"/v1/jobs/{spare}/cancel").json()["id"]  # a finished job
    for role in ("reader", "contributor", "admin"):
        site.keys[role] = make_key(session_factory, site.id, role)
    site.spare_key = client.post("/v1/keys", json={"site_id": site.id, "role": "reader"}).json()["id"]
    return site


@pytest.fixture
def world(client, worker, session_factory, rng):
    """Sites A and B with a walk, maps, a finished and a queued job and keys of every role each."""
    sites = [_site(client, session_factory, rng, name) for name in ("site A", "site B")]
    for site in sites:
        assert worker.run_once() == site.job
        done = client.get(f"/v1/jobs/{site.job}").json()
        site.map, site.map2 = done["result"]["maps"]["accumulated"], done["result"]["maps"]["best"]
        queued = client.post("/v1/jobs", json={"kind": "transform_map", "map_id": site.map})
        site.queued_job = queued.json()["id"]
    return sites


@dataclass(frozen=True)
class Endpoint:
    """One route: the least role it needs, how to call it for a site, the answer expected with the
    right key, and what another site's key sees ("404", "hidden" for lists, None: not site data)."""

    method: str
    path: str
    role: str
    request: object  # (Site) -> dict of path values and httpx keyword arguments
    ok: int = 200
    other_site: str | None = "404"


def _walk_upload(s: Site) -> dict:
    return {"data": {"site_id": str(s.id)}, "files": {"file": ("x.csv", "dx_m,dy_m\n0.5,0.1\n0.4,0.2\n")}}


def _map_upload(s: Site) -> dict:
    doc = '{"format":"feetslam-hexmap","version":1,"hex_radius_m":0.5,"alpha":0.8,"hexes":[]}'
    return {"params": {"site_id": s.id}, "content": doc, "headers": {"content-type": "application/json"}}


#: deletes the site and its keys: the right-key test runs it last
SITE_DELETE = ("DELETE", "/v1/sites/{site_id}")


ENDPOINTS = [
    Endpoint(
        "POST", "/v1/sites", "global admin", lambda s: {"json": {"name": f"new {next(_names)}"}}, 201, None
    ),
    Endpoint("GET", "/v1/sites", "reader", lambda s: {}, other_site="hidden"),
    Endpoint("GET", "/v1/sites/{site_id}", "reader", lambda s: {"site_id": s.id}),
    Endpoint(*SITE_DELETE, "admin", lambda s: {"site_id": s.id}, 204),
    Endpoint(
        "PATCH",
        "/v1/sites/{site_id}",
        "admin",
        lambda s: {"site_id": s.id, "json": {"map_joining": "automatic"}},
    ),
    # the world's joins are queued, not run: the site has no map yet (404 saying so)
    Endpoint("GET", "/v1/sites/{site_id}/map", "reader", lambda s: {"site_id": s.id}, 404),
    Endpoint("GET", "/v1/sites/{site_id}/map/suggestions", "reader", lambda s: {"site_id": s.id}, 404),
    Endpoint("GET", "/v1/sites/{site_id}/map/versions", "reader", lambda s: {"site_id": s.id}),
    Endpoint("GET", "/v1/sites/{site_id}/map/contributions", "reader", lambda s: {"site_id": s.id}),
    Endpoint("POST", "/v1/sites/{site_id}/map/join", "contributor", lambda s: {"site_id": s.id}),
    Endpoint("POST", "/v1/sites/{site_id}/map/rebuild", "contributor", lambda s: {"site_id": s.id}, 404),
    Endpoint("POST", "/v1/walks", "contributor", _walk_upload, 201),
    Endpoint("GET", "/v1/walks", "reader", lambda s: {}, other_site="hidden"),
    Endpoint("GET", "/v1/walks/{walk_id}", "reader", lambda s: {"walk_id": s.walk}),
    Endpoint("GET", "/v1/walks/{walk_id}/steps", "reader", lambda s: {"walk_id": s.walk}),
    Endpoint("GET", "/v1/walks/{walk_id}/levels", "reader", lambda s: {"walk_id": s.walk}),
    Endpoint("DELETE", "/v1/walks/{walk_id}", "admin", lambda s: {"walk_id": s.spare_walk}, 204),
    Endpoint("POST", "/v1/maps", "contributor", _map_upload, 201),
    Endpoint("GET", "/v1/maps", "reader", lambda s: {}, other_site="hidden"),
    Endpoint("POST", "/v1/maps/entropy", "reader", lambda s: {"json": {"map_ids": [s.map, s.map2]}}),
    Endpoint("GET", "/v1/maps/{map_id}", "reader", lambda s: {"map_id": s.map}),
    Endpoint("GET", "/v1/maps/{map_id}/file", "reader", lambda s: {"map_id": s.map}),
    Endpoint("DELETE", "/v1/maps/{map_id}", "admin", lambda s: {"map_id": s.spare_map}, 204),
    Endpoint("GET", "/v1/maps/{map_id}/entropy", "reader", lambda s: {"map_id": s.map}),
    Endpoint("GET", "/v1/maps/{map_id}/hex-entropies", "reader", lambda s: {"map_id": s.map}),
    Endpoint(
        "GET",
        "/v1/maps/{map_id}/compare/{other_id}",
        "reader",
        lambda s: {"map_id": s.map, "other_id": s.map2},
    ),
    Endpoint("GET", "/v1/maps/{map_id}/render.svg", "reader", lambda s: {"map_id": s.map}),
    Endpoint("GET", "/v1/maps/{map_id}/render.png", "reader", lambda s: {"map_id": s.map}),
    Endpoint(
        "POST", "/v1/jobs", "contributor", lambda s: {"json": {"kind": "transform_map", "map_id": s.map}}, 202
    ),
    Endpoint("GET", "/v1/jobs", "reader", lambda s: {}, other_site="hidden"),
    Endpoint("GET", "/v1/jobs/{job_id}", "reader", lambda s: {"job_id": s.job}),
    Endpoint("POST", "/v1/jobs/{job_id}/cancel", "contributor", lambda s: {"job_id": s.queued_job}),
    Endpoint("DELETE", "/v1/jobs/{job_id}", "admin", lambda s: {"job_id": s.spare_job}, 204),
    Endpoint("GET", "/v1/jobs/{job_id}/path", "reader", lambda s: {"job_id": s.job}),
    Endpoint("GET", "/v1/jobs/{job_id}/paths", "reader", lambda s: {"job_id": s.job}),
    Endpoint("GET", "/v1/jobs/{job_id}/entropy-series", "reader", lambda s: {"job_id": s.job}),
    # a FootSLAM job has no localisation (a localize job's is tested in tests/worker/test_localize.py)
    Endpoint("GET", "/v1/jobs/{job_id}/localization", "reader", lambda s: {"job_id": s.job}, 404),
    Endpoint("POST", "/v1/keys", "admin", lambda s: {"json": {"site_id": s.id, "role": "reader"}}, 201),
    Endpoint("GET", "/v1/keys", "admin", lambda s: {}, other_site="hidden"),
    Endpoint("GET", "/v1/keys/current", "reader", lambda s: {}, other_site=None),
    Endpoint("DELETE", "/v1/keys/{key_id}", "admin", lambda s: {"key_id": s.spare_key}),
    Endpoint("GET", "/", "reader", lambda s: {}, other_site="hidden"),
    Endpoint("GET", "/sites/{site_id}", "reader", lambda s: {"site_id": s.id}),
    Endpoint("GET", "/maps/{map_id}", "reader", lambda s: {"map_id": s.map}),
    Endpoint("GET", "/jobs/{job_id}", "reader", lambda s: {"job_id": s.job}),
    Endpoint("GET", "/jobs/{job_id}/results", "reader", lambda s: {"job_id": s.job}),
]
#: Routes that need no key: the health check, the documentation, the session cookie endpoints (they
#: check the key they are given), the pages' static files and login page.
KEYLESS = {
    ("GET", "/healthz"),
    ("POST", "/v1/session"),
    ("DELETE", "/v1/session"),
    ("GET", "/openapi.json"),
    ("GET", "/docs"),
    ("GET", "/docs/oauth2-redirect"),
    ("GET", "/redoc"),
}
_GENERIC_PARAMS = {"site_id": "id", "walk_id": "walk", "map_id": "map", "other_id": "map2", "job_id": "job"}


def _routes(app) -> set[tuple[str, str]]:
    found = set()
    for rc in iter_route_contexts(app.routes):
        for method in getattr(rc, "methods", None) or ():
            if method != "HEAD":
                found.add((method, rc.path))
    return found


def _generic(method: str, path: str) -> Endpoint | None:
    """A GET route of another package (a page) whose path parameters are all known ids."""
    names = re.findall(r"{(\w+)}", path)
    if method != "GET" or not all(n in _GENERIC_PARAMS for n in names):
        return None
    return Endpoint(
        method,
        path,
        "reader",
        lambda s: {n: getattr(s, _GENERIC_PARAMS[n]) for n in names},
        other_site="404" if names else None,
    )


def _all_endpoints(app) -> list[Endpoint]:
    known = {(e.method, e.path): e for e in ENDPOINTS}
    out = list(ENDPOINTS)
    for method, path in sorted(_routes(app) - set(known) - KEYLESS):
        if not is_public(path) and (e := _generic(method, path)) is not None:
            out.append(e)
    return out


def _call(client: TestClient, e: Endpoint, site: Site, key: str | None, **override):
    args = dict(e.request(site))
    values = {n: args.pop(n) for n in re.findall(r"{(\w+)}", e.path)} | override
    url = e.path.format(**values)
    headers = dict(args.pop("headers", {}))
    if key is not None:
        headers["Authorization"] = f"Bearer {key}"
    return client.request(e.method, url, headers=headers, **args)


def test_every_route_is_covered(app):
    routes = _routes(app)
    covered = {(e.method, e.path) for e in _all_endpoints(app)} | KEYLESS
    uncovered = sorted(r for r in routes - covered if not is_public(r[1]))
    assert uncovered == [], f"routes without an access test (add them to ENDPOINTS): {uncovered}"
    assert {(e.method, e.path) for e in ENDPOINTS} <= routes  # no stale entries


def test_without_a_key_every_endpoint_answers_401(app, anonymous, world):
    a, _ = world
    wrong = []
    for e in _all_endpoints(app):
        for key in (None, "fs_000000000000_" + "A" * 43, "not a key"):
            r = _call(anonymous, e, a, key)
            if r.status_code != 401 or r.headers.get("www-authenticate") != 'Bearer realm="feetslam"':
                wrong.append((e.method, e.path, key, r.status_code))
            elif not r.headers["content-type"].startswith("application/problem+json"):
                wrong.append((e.method, e.path, key, r.headers["content-type"]))
    assert wrong == []
    health = anonymous.get("/healthz")  # keyless; 503 here: the world's jobs are queued and no worker runs
    assert health.status_code == 503 and health.json()["queue"]["live_workers"] == 0


def test_a_browser_without_a_key_is_sent_to_the_login_page(anonymous, world):
    a, _ = world
    r = anonymous.get(f"/maps/{a.map}?units=nats", headers={"accept": "text/html"}, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == f"/login?next=/maps/{a.map}%3Funits%3Dnats"
    r = anonymous.get(f"/v1/maps/{a.map}", headers={"accept": "text/html"}, follow_redirects=False)
    assert r.status_code == 401  # the JSON API never redirects


def _normalised(r, ident) -> tuple:
    """A 404 answer with the asked-for id replaced (in "... <id> does not exist" and in paths), to
    compare the answers about two ids: status, media type and the whole body must then be equal."""
    body = re.sub(rf"(\w) {re.escape(str(ident))} does not exist", r"\1 ID does not exist", r.text)
    body = re.sub(rf"/{re.escape(str(ident))}(?=[/\"?])", "/ID", body)
    return r.status_code, r.headers["content-type"], body


def test_a_key_of_another_site_gets_404_as_for_a_missing_id(app, anonymous, world):
    a, b = world
    wrong = []
    for e in _all_endpoints(app):
        if e.other_site is None:
            continue
        need = "admin" if e.role == "global admin" else e.role
        r = _call(anonymous, e, a, b.keys[need])
        if e.other_site == "hidden":  # a list: none of A's rows, nothing of A's name
            if r.status_code != 200:
                wrong.append((e.method, e.path, r.status_code))
            elif e.path.startswith("/v1/"):
                items = r.json()["items"]
                if any(
                    i.get("site_id") == a.id or i.get("id") == a.id and e.path == "/v1/sites" for i in items
                ):
                    wrong.append((e.method, e.path, "lists a row of site A"))
            elif a.name in r.text:
                wrong.append((e.method, e.path, "shows site A"))
            continue
        if r.status_code != 404:
            wrong.append((e.method, e.path, r.status_code, r.text[:200]))
            continue
        if e.path.startswith("/v1/") and not r.headers["content-type"].startswith("application/problem+json"):
            wrong.append((e.method, e.path, r.headers["content-type"]))
            continue
        # the very same answer as for an id that does not exist, asked with site A's own key
        ids = e.request(a)
        missing_name, missing_id = next(
            ((n, v) for n, v in ids.items() if n.endswith("_id") and not isinstance(v, dict)), (None, None)
        )
        if missing_name is None:  # the id is in the body or the form: compare the problem's shape only
            body = r.json()
            if body["title"] != "Not found" or "does not exist" not in body["detail"]:
                wrong.append((e.method, e.path, body))
            continue
        absent = 999_999 if missing_name != "key_id" else "abcdef012345"
        r_missing = _call(anonymous, e, a, a.keys[need], **{missing_name: absent})
        if _normalised(r, missing_id) != _normalised(r_missing, absent):
            wrong.append((e.method, e.path, _normalised(r, missing_id), _normalised(r_missing, absent)))
    assert wrong == []
    # lists filtered by another site's id are empty, not an error
    for path in ("/v1/walks", "/v1/maps", "/v1/keys"):
        page = anonymous.get(
            path, params={"site_id": a.id}, headers={"Authorization": f"Bearer {b.keys['admin']}"}
        )
        assert page.status_code == 200 and page.json()["total"] == 0, path


def test_too_low_a_role_gets_403(app, anonymous, world):
    a, _ = world
    lower = {
        "contributor": ["reader"],
        "admin": ["reader", "contributor"],
        "global admin": ["reader", "contributor", "admin"],
    }
    wrong, checked = [], 0
    for e in _all_endpoints(app):
        for role in lower.get(e.role, []):
            r = _call(anonymous, e, a, a.keys[role])
            checked += 1
            if r.status_code != 403 or r.json()["title"] != "Forbidden":
                wrong.append((e.method, e.path, role, r.status_code))
    assert wrong == [] and checked >= 15


def test_the_right_key_gets_through(app, anonymous, client, world):
    a, _ = world
    wrong = []
    for e in _all_endpoints(app):
        if (e.method, e.path) == SITE_DELETE:
            continue
        key = client.headers["Authorization"][7:] if e.role == "global admin" else a.keys[e.role]
        r = _call(anonymous, e, a, key)
        if r.status_code != e.ok:
            wrong.append((e.method, e.path, r.status_code, r.text[:300]))
    assert wrong == []
    # what a site key made landed in its site
    mine = anonymous.get("/v1/maps", headers={"Authorization": f"Bearer {a.keys['reader']}"}).json()
    assert {m["site_id"] for m in mine["items"]} == {a.id} and mine["total"] == 3
    # last: the site's admin deletes the site, and with it every key of the site; not while jobs of
    # it are queued (409), so the admin cancels them first
    (delete_site,) = (e for e in ENDPOINTS if (e.method, e.path) == SITE_DELETE)
    assert _call(anonymous, delete_site, a, a.keys["admin"]).status_code == 409
    admin = {"Authorization": f"Bearer {a.keys['admin']}"}
    for job in anonymous.get("/v1/jobs", params={"status": "queued"}, headers=admin).json()["items"]:
        assert anonymous.post(f"/v1/jobs/{job['id']}/cancel", headers=admin).status_code == 200
    assert _call(anonymous, delete_site, a, a.keys["admin"]).status_code == 204
    gone = anonymous.get("/v1/sites", headers={"Authorization": f"Bearer {a.keys['reader']}"})
    assert gone.status_code == 401
