"""Access keys: the shown-once format and what is stored (SHA-256 of the secret, checked here with
hashlib), revocation, what a site admin may and may not do, the browser's key cookie, the first key of
a fresh database, and the `feetslam keys` command."""

from __future__ import annotations

import base64
import hashlib
import re

import pytest
from sqlalchemy import inspect, select, text

from app.cli import main as cli_main
from app.db.models import ApiKey
from app.services import keys, scope
from tests.helpers import make_key

KEY_RE = re.compile(r"^fs_([0-9a-f]{12})_([A-Za-z0-9_-]{43})$")


def _auth(key: str) -> dict:
    return {"Authorization": f"Bearer {key}"}


def test_a_key_is_32_random_bytes_stored_only_as_its_sha256(client, session_factory, engine):
    made = [client.post("/v1/keys", json={"site_id": None, "role": "reader"}).json() for _ in range(20)]
    for k in made:
        m = KEY_RE.match(k["key"])
        assert m and m.group(1) == k["id"]
        assert len(base64.urlsafe_b64decode(m.group(2) + "=")) == 32
    secrets = [KEY_RE.match(k["key"]).group(2) for k in made]
    assert len(set(secrets)) == len({k["id"] for k in made}) == 20
    with session_factory() as s:
        rows = {r.id: r for r in s.scalars(select(ApiKey))}
    for k, secret in zip(made, secrets, strict=True):
        assert rows[k["id"]].secret_sha256 == hashlib.sha256(secret.encode()).hexdigest()
    # no secret (nor any key text) anywhere in the database
    with engine.connect() as conn:
        dump = " ".join(
            str(row)
            for table in inspect(engine).get_table_names()
            for row in conn.execute(text(f"SELECT * FROM {table}"))
        )
    assert not any(secret in dump for secret in secrets)
    # lists never show the secret
    listed = client.get("/v1/keys", params={"limit": 500}).json()
    assert listed["total"] == 21 and all("key" not in k for k in listed["items"])


def test_wrong_secret_malformed_and_revoked_keys_get_401(anonymous, client, session_factory, site_id):
    key = make_key(session_factory, site_id, "reader")
    key_id, secret = KEY_RE.match(key).groups()
    assert anonymous.get("/v1/sites", headers=_auth(key)).status_code == 200
    flipped = secret[:-1] + ("A" if secret[-1] != "A" else "B")
    for bad in (f"fs_{key_id}_{flipped}", key[:-1], key + "x", key.upper(), f"Basic {key}"):
        r = anonymous.get(
            "/v1/sites", headers={"Authorization": f"Bearer {bad}" if "Basic" not in bad else bad}
        )
        assert r.status_code == 401, bad
    assert client.delete(f"/v1/keys/{key_id}").json()["revoked_at"] is not None
    r = anonymous.get("/v1/sites", headers=_auth(key))
    assert r.status_code == 401 and "revoked" in r.json()["detail"]
    assert client.delete(f"/v1/keys/{key_id}").status_code == 409  # revoked already
    with session_factory() as s:
        assert keys.authenticate(s, key) is None


def test_what_a_site_admin_may_do(anonymous, client, session_factory):
    a = client.post("/v1/sites", json={"name": "A"}).json()["id"]
    b = client.post("/v1/sites", json={"name": "B"}).json()["id"]
    admin_a = _auth(make_key(session_factory, a, "admin"))
    key_b = make_key(session_factory, b, "reader")
    # a key of its own site: site_id omitted means the caller's site
    made = anonymous.post("/v1/keys", json={"role": "contributor", "name": "uploader"}, headers=admin_a)
    assert made.status_code == 201 and made.json()["site_id"] == a and made.json()["name"] == "uploader"
    me = anonymous.get("/v1/keys/current", headers=_auth(made.json()["key"])).json()
    assert me == {"id": made.json()["id"], "site_id": a, "role": "contributor"}
    r = anonymous.post("/v1/keys", json={"site_id": None, "role": "reader"}, headers=admin_a)
    assert r.status_code == 403 and "global" in r.json()["detail"]
    r = anonymous.post("/v1/keys", json={"site_id": b, "role": "admin"}, headers=admin_a)
    assert r.status_code == 404 and r.json()["detail"] == f"site {b} does not exist"
    r = anonymous.post("/v1/sites", json={"name": "C"}, headers=admin_a)
    assert r.status_code == 403 and "global admin" in r.json()["detail"]
    listed = anonymous.get("/v1/keys", headers=admin_a).json()
    assert {k["site_id"] for k in listed["items"]} == {a} and listed["total"] == 2
    assert anonymous.delete(f"/v1/keys/{key_b[3:15]}", headers=admin_a).status_code == 404
    assert anonymous.get("/v1/sites", headers=_auth(key_b)).status_code == 200  # untouched
    r = anonymous.post("/v1/keys", json={"role": "owner"}, headers=admin_a)
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body.role"


def test_a_site_keys_upload_goes_to_its_site_and_site_less_maps_are_global_only(
    anonymous, client, session_factory
):
    a = client.post("/v1/sites", json={"name": "A"}).json()["id"]
    doc = '{"format":"feetslam-hexmap","version":1,"hex_radius_m":0.5,"alpha":0.8,"hexes":[]}'
    ctype = {"content-type": "application/json"}
    contributor = make_key(session_factory, a, "contributor")
    r = anonymous.post("/v1/maps", content=doc, headers=ctype | _auth(contributor))
    assert r.status_code == 201 and r.json()["site_id"] == a
    loose = client.post("/v1/maps", content=doc, headers=ctype).json()  # the global admin's, no site
    assert loose["site_id"] is None
    r = anonymous.get(f"/v1/maps/{loose['id']}", headers=_auth(contributor))
    assert r.status_code == 404
    assert client.get(f"/v1/maps/{loose['id']}").status_code == 200


def test_the_key_cookie_for_the_pages(anonymous, session_factory, site_id):
    key = make_key(session_factory, site_id, "contributor")
    r = anonymous.post("/v1/session", json={"key": key[:-2] + "zz"})
    assert r.status_code == 401 and "set-cookie" not in r.headers
    r = anonymous.post("/v1/session", json={"key": key})
    cookie = r.headers["set-cookie"]
    assert r.status_code == 204 and cookie.startswith(f"feetslam_key={key};")
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie and "Path=/" in cookie
    assert anonymous.get(f"/sites/{site_id}").status_code == 200  # the cookie is the key
    doc = '{"format":"feetslam-hexmap","version":1,"hex_radius_m":0.5,"alpha":0.8,"hexes":[]}'
    post = {"content": doc, "headers": {"content-type": "application/json"}}
    other = anonymous.post(
        "/v1/maps", **post | {"headers": post["headers"] | {"origin": "https://evil.example"}}
    )
    assert other.status_code == 403 and "pages" in other.json()["detail"]
    fetched = anonymous.post(
        "/v1/maps", **post | {"headers": post["headers"] | {"sec-fetch-site": "cross-site"}}
    )
    assert fetched.status_code == 403
    same = anonymous.post("/v1/maps", **post | {"headers": post["headers"] | {"origin": "http://testserver"}})
    assert same.status_code == 201 and same.json()["site_id"] == site_id
    r = anonymous.delete("/v1/session")
    assert r.status_code == 204 and 'feetslam_key=""' in r.headers["set-cookie"]
    anonymous.cookies.clear()
    assert anonymous.get(f"/v1/sites/{site_id}").status_code == 401


def test_the_first_key_of_a_fresh_database(session_factory):
    with scope.internal(), session_factory() as s:
        first = keys.bootstrap_admin_key(s)
        assert KEY_RE.match(first)
        assert keys.bootstrap_admin_key(s) is None  # the database has a key now
        principal = keys.authenticate(s, first)
    assert principal.site_id is None and principal.role == "admin"


def test_keys_command_creates_lists_and_revokes(db_url, client, anonymous, capsys, site_id):
    assert cli_main(["keys", "create", "--site", "test building", "--role", "contributor", "--name", "cli",
                     "--database-url", db_url]) == 0  # fmt: skip
    out = capsys.readouterr().out.splitlines()
    key = out[-1]
    assert KEY_RE.match(key) and out[0].startswith(f"created key {key[3:15]} (contributor, site {site_id})")
    me = anonymous.get("/v1/keys/current", headers=_auth(key)).json()
    assert me == {"id": key[3:15], "site_id": site_id, "role": "contributor"}
    assert cli_main(["keys", "list", "--site", str(site_id), "--database-url", db_url]) == 0
    listing = capsys.readouterr().out
    assert key[3:15] in listing and "cli" in listing and key[16:] not in listing
    assert cli_main(["keys", "revoke", key[3:15], "--database-url", db_url]) == 0
    assert anonymous.get("/v1/keys/current", headers=_auth(key)).status_code == 401
    assert (
        cli_main(["keys", "create", "--site", "nowhere", "--role", "reader", "--database-url", db_url]) == 2
    )
    err = capsys.readouterr().err
    assert err == "feetslam keys: error: no site with id or name 'nowhere'\n"
    assert cli_main(["keys", "create", "--global", "--role", "admin", "--database-url", db_url]) == 0
    assert "every site" in capsys.readouterr().out


@pytest.mark.parametrize("role", ["reader", "contributor", "admin"])
def test_roles_are_ordered(role, session_factory, site_id, anonymous):
    key = make_key(session_factory, site_id, role)
    can_upload = anonymous.post(
        "/v1/walks",
        data={"site_id": site_id},
        files={"file": ("w.csv", "dx_m,dy_m\n0.5,0.1\n")},
        headers=_auth(key),
    )
    assert can_upload.status_code == (403 if role == "reader" else 201)
    walk = can_upload.json().get("id", 1)
    assert anonymous.delete(f"/v1/walks/{walk}", headers=_auth(key)).status_code == (
        204 if role == "admin" else 403
    )


def test_verified_keys_are_remembered_for_key_cache_s(settings, session_factory, db_url, site_id, capsys):
    """A key revoked through another process (here the CLI) stops working within key_cache_s; one
    revoked through this process's API at once."""
    import time

    from fastapi.testclient import TestClient

    from app.main import create_app

    app = create_app(settings.model_copy(update={"key_cache_s": 0.5}), session_factory)
    admin = make_key(session_factory, None, "admin")
    with TestClient(app) as c:
        key, other = (make_key(session_factory, site_id, "reader") for _ in range(2))
        for k in (key, other):
            assert c.get("/v1/keys/current", headers=_auth(k)).status_code == 200
        assert cli_main(["keys", "revoke", key[3:15], "--database-url", db_url]) == 0
        revoked_at = time.monotonic()
        first = c.get("/v1/keys/current", headers=_auth(key)).status_code
        if time.monotonic() - revoked_at < 0.4:  # still inside the cache time: trusted
            assert first == 200
        time.sleep(0.6)
        assert c.get("/v1/keys/current", headers=_auth(key)).status_code == 401
        assert c.delete(f"/v1/keys/{other[3:15]}", headers=_auth(admin)).status_code == 200
        assert c.get("/v1/keys/current", headers=_auth(other)).status_code == 401  # forgotten at once
    capsys.readouterr()
