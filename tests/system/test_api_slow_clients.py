"""Slow clients are cut off: a request head trickled byte by byte closes the connection after
``header_timeout_s``, a stalled body gets 408 after ``body_timeout_s``, and meanwhile the server answers
others. The session cookie is Secure when the request came over https (directly or from a trusted proxy)."""

from __future__ import annotations

import socket
import threading
import time

import pytest
import uvicorn
from fastapi.testclient import TestClient

from app.api import slow_clients
from app.main import create_app


@pytest.fixture
def live_server(settings, session_factory):
    """The app under a real uvicorn (our h11 protocol with the head deadline) on a free port."""
    settings = settings.model_copy(update={"header_timeout_s": 0.6, "body_timeout_s": 0.6})
    app = create_app(settings, session_factory)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = uvicorn.Config(
        app,
        host="127.0.0.1",
        port=port,
        log_level="warning",
        lifespan="off",
        http=slow_clients.head_deadline_protocol(settings.header_timeout_s),
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.02)
    yield port
    server.should_exit = True
    thread.join(10)


def _read_all(sock: socket.socket, limit_s: float) -> tuple[bytes, float]:
    """Everything the server sends until it closes the connection, and when it closed (s from now)."""
    t0, data = time.monotonic(), b""
    sock.settimeout(limit_s)
    while True:
        chunk = sock.recv(65536)
        if not chunk:
            return data, time.monotonic() - t0
        data += chunk


def test_a_trickled_request_head_is_cut_off(live_server):
    with socket.create_connection(("127.0.0.1", live_server)) as sock:
        t0 = time.monotonic()
        head = b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 100
        closed = False
        for byte in head:  # one byte every 0.1 s: uvicorn's keep-alive timer alone restarts each time
            try:
                sock.sendall(bytes([byte]))
            except OSError:
                closed = True
                break
            time.sleep(0.1)
            if time.monotonic() - t0 > 3:
                break
        if not closed:
            data, _ = _read_all(sock, 2.0)
            assert data == b""
        assert time.monotonic() - t0 < 3.0  # cut off after ~0.6 s, not after the 10 s of trickling
    # the server still answers others
    with socket.create_connection(("127.0.0.1", live_server)) as sock:
        sock.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        data, _ = _read_all(sock, 5.0)
        assert data.startswith(b"HTTP/1.1 200")


def test_a_stalled_body_gets_408_and_nothing_is_stored(live_server, admin_key, client):
    body = b'{"name": "slow site"}'
    with socket.create_connection(("127.0.0.1", live_server)) as sock:
        sock.sendall(
            b"POST /v1/sites HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
            + f"Authorization: Bearer {admin_key}\r\nContent-Length: {len(body)}\r\n\r\n".encode()
            + body[:5]
        )
        data, after_s = _read_all(sock, 5.0)
    assert data.startswith(b"HTTP/1.1 408"), data[:200]
    assert b"application/problem+json" in data and b"did not arrive in time" in data
    assert 0.5 < after_s < 3.0
    assert client.get("/v1/sites").json()["total"] == 0


def test_session_cookie_is_secure_over_https_and_from_a_trusted_proxy(settings, session_factory, admin_key):
    def cookie(base_url: str, trusted: str, headers: dict) -> str:
        app = create_app(settings.model_copy(update={"forwarded_allow_ips": trusted}), session_factory)
        with TestClient(app, base_url=base_url) as c:
            r = c.post("/v1/session", json={"key": admin_key}, headers=headers)
            assert r.status_code == 204, r.text
            return r.headers["set-cookie"].lower()

    assert "secure" not in cookie("http://testserver", "127.0.0.1", {})
    assert "secure" in cookie("https://testserver", "127.0.0.1", {})
    proxied = {"X-Forwarded-Proto": "https", "X-Forwarded-For": "203.0.113.9"}
    assert "secure" in cookie("http://testserver", "*", proxied)  # TestClient's peer is 'testclient'
    assert "secure" not in cookie("http://testserver", "127.0.0.1", proxied)  # an untrusted peer's header
