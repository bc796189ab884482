"""Load test: 16 clients at once uploading walks and maps and querying entropy against a real
`feetslam serve` on 127.0.0.1, on SQLite and on PostgreSQL; prints requests per second, latency
percentiles per kind of request, errors (must be 0) and whether the stored rows equal the accepted
uploads (every accepted id stored, nothing else).

    .venv/bin/python bench/load_bench.py [--duration-s 60] [--clients 16] [--backends sqlite,postgres]
        [--postgres-admin-url postgresql+psycopg://postgres@127.0.0.1:5432/postgres]

Each run is bounded (--duration-s, --max-requests) and on loopback only. PostgreSQL gets a fresh
database (feetslam_load_<pid>) on the server of --postgres-admin-url, dropped afterwards. The clients
are raw asyncio HTTP/1.1 keep-alive connections with a contributor key of one site, so that on a small
machine the load generator takes little CPU from the server. Mix: 25 % walk uploads (multipart CSV),
25 % map uploads (JSON), 35 % GET /v1/maps/{id}/entropy of an accepted map, 15 % POST /v1/maps/entropy
over two or three of them.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from app.cli.serve import KEY_LINE_PREFIX
from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap

if __package__:  # imported as bench.load_bench (tests/system/test_api_load.py)
    from ._http import read_response
else:  # run as a script: bench/, the script's directory, is first on sys.path
    from _http import read_response

REPO = Path(__file__).resolve().parents[1]

OPS = ("upload_walk", "upload_map", "entropy", "common_entropy")
WEIGHTS = np.array([0.25, 0.25, 0.35, 0.15])
BOUNDARY = "feetslamloadbench"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _steps_m(rng: np.random.Generator, n: int) -> np.ndarray:
    heading_rad = np.cumsum(rng.normal(0.0, 0.3, n))
    return 0.7 * np.stack([np.cos(heading_rad), np.sin(heading_rad)], axis=1)


def make_bodies(rng: np.random.Generator, n: int = 40) -> tuple[list[bytes], list[bytes]]:
    """Distinct walk CSVs (50-300 steps) and map files (walks of 100-400 steps) to upload."""
    walks, maps = [], []
    for _ in range(n):
        steps = _steps_m(rng, int(rng.integers(50, 300)))
        walks.append(("dx_m,dy_m\n" + "".join(f"{dx!r},{dy!r}\n" for dx, dy in steps.tolist())).encode())
        xy = np.vstack([[0.0, 0.0], np.cumsum(_steps_m(rng, int(rng.integers(100, 400))), axis=0)])
        maps.append(tm.dumps(TransitionMap.from_path(xy)).encode())
    return walks, maps


def _request(method: str, path: str, key: str, body: bytes = b"", ctype: str | None = None) -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {key}\r\n"
    if ctype:
        head += f"Content-Type: {ctype}\r\n"
    if body or method == "POST":
        head += f"Content-Length: {len(body)}\r\n"
    return (head + "\r\n").encode() + body


def walk_request(key: str, site_id: int, csv: bytes, name: str) -> bytes:
    parts = (
        (
            f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="site_id"\r\n\r\n{site_id}\r\n'
            f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="file"; filename="{name}.csv"\r\n'
            "Content-Type: text/csv\r\n\r\n"
        ).encode()
        + csv
        + f"\r\n--{BOUNDARY}--\r\n".encode()
    )
    return _request("POST", "/v1/walks", key, parts, f"multipart/form-data; boundary={BOUNDARY}")


async def _send(reader, writer, raw: bytes) -> tuple[int, bytes]:
    writer.write(raw)
    status, body = await read_response(reader)
    return int(status.split()[1]), body


class Load:
    """Shared state of one run: accepted ids, latencies and errors per kind of request."""

    def __init__(self, key: str, site_id: int, walks: list[bytes], maps: list[bytes], seed_map: int):
        self.key, self.site_id = key, site_id
        self.walks, self.maps = walks, maps
        self.walk_ids: list[int] = []
        self.map_ids: list[int] = [seed_map]
        self.latency_s: dict[str, list[float]] = {op: [] for op in OPS}
        self.errors: list[str] = []

    def build(self, op: str, rng: np.random.Generator) -> tuple[bytes, int]:
        if op == "upload_walk":
            i = int(rng.integers(len(self.walks)))
            return walk_request(self.key, self.site_id, self.walks[i], f"walk{i}"), 201
        if op == "upload_map":
            body = self.maps[int(rng.integers(len(self.maps)))]
            return _request(
                "POST", f"/v1/maps?site_id={self.site_id}", self.key, body, "application/json"
            ), 201
        if op == "entropy":
            mid = self.map_ids[int(rng.integers(len(self.map_ids)))]
            return _request("GET", f"/v1/maps/{mid}/entropy", self.key), 200
        ids = [self.map_ids[int(j)] for j in rng.integers(len(self.map_ids), size=int(rng.integers(2, 4)))]
        body = json.dumps({"map_ids": ids}).encode()
        return _request("POST", "/v1/maps/entropy", self.key, body, "application/json"), 200

    async def client(self, port: int, seed: int, stop_at: float, budget: list[int]) -> None:
        rng = np.random.default_rng(seed)
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        try:
            while time.perf_counter() < stop_at and budget[0] > 0:
                budget[0] -= 1
                op = OPS[int(rng.choice(len(OPS), p=WEIGHTS))]
                raw, expected = self.build(op, rng)
                t0 = time.perf_counter()
                status, body = await _send(reader, writer, raw)
                self.latency_s[op].append(time.perf_counter() - t0)
                if status != expected:
                    self.errors.append(f"{op}: {status} {body[:200]!r}")
                elif op == "upload_walk":
                    self.walk_ids.append(json.loads(body)["id"])
                elif op == "upload_map":
                    self.map_ids.append(json.loads(body)["id"])
        except (OSError, asyncio.IncompleteReadError) as exc:
            self.errors.append(f"connection: {type(exc).__name__}: {exc}")
        finally:
            writer.close()


async def _run_clients(load: Load, port: int, clients: int, duration_s: float, max_requests: int) -> float:
    budget = [max_requests]
    t0 = time.perf_counter()
    stop_at = t0 + duration_s
    await asyncio.gather(*(load.client(port, 1000 + c, stop_at, budget) for c in range(clients)))
    return time.perf_counter() - t0


def _start_server(url: str, folder: Path) -> tuple[subprocess.Popen, int, str, Path]:
    import httpx

    port = _free_port()
    log = folder / "serve.log"
    with open(log, "wb") as out:
        server = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "app",
                "serve",
                "--port",
                str(port),
                "--workers",
                "0",
                "--database-url",
                url,
            ],
            cwd=REPO,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(f"the server stopped: {log.read_text()[-2000:]}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            time.sleep(0.1)
    lines = [x for x in log.read_text().splitlines() if x.startswith(KEY_LINE_PREFIX)]
    if not lines:
        server.kill()
        raise RuntimeError("the server printed no admin key: is the database fresh?")
    return server, port, lines[-1][len(KEY_LINE_PREFIX) :].strip(), log


def _stored_ids(url: str, site_id: int) -> tuple[set[int], set[int]]:
    """The walk and map ids of the site in the database itself (not through the API)."""
    from sqlalchemy import select

    from app.db.models import Map, Walk
    from app.db.session import make_engine

    engine = make_engine(url)
    try:
        with engine.connect() as conn:
            walks = set(conn.scalars(select(Walk.id).where(Walk.site_id == site_id)))
            maps = set(conn.scalars(select(Map.id).where(Map.site_id == site_id)))
    finally:
        engine.dispose()
    return walks, maps


def run_backend(url: str, duration_s: float, clients: int, max_requests: int, seed: int = 2026) -> dict:
    """One bounded load run against a fresh `feetslam serve` on ``url`` (an empty database)."""
    import httpx

    walks, maps = make_bodies(np.random.default_rng(seed))
    with tempfile.TemporaryDirectory() as tmp:
        server, port, admin_key, _ = _start_server(url, Path(tmp))
        try:
            base = f"http://127.0.0.1:{port}"
            with httpx.Client(
                base_url=base, timeout=30, headers={"Authorization": f"Bearer {admin_key}"}
            ) as c:
                site_id = c.post("/v1/sites", json={"name": "load test"}).json()["id"]
                key = c.post("/v1/keys", json={"site_id": site_id, "role": "contributor"}).json()["key"]
                seed_map = c.post(
                    f"/v1/maps?site_id={site_id}",
                    content=maps[0],
                    headers={"content-type": "application/json"},
                ).json()["id"]
            load = Load(key, site_id, walks, maps, seed_map)
            wall_s = asyncio.run(_run_clients(load, port, clients, duration_s, max_requests))
        finally:
            server.terminate()
            server.wait(30)
    stored_walks, stored_maps = _stored_ids(url, site_id)
    all_s = np.concatenate([np.asarray(v) for v in load.latency_s.values() if v])
    n = int(all_s.size)

    def pct_ms(values, q):
        return round(float(np.percentile(np.asarray(values) * 1e3, q)), 2) if len(values) else None

    return {
        "database": url.split(":", 1)[0],
        "clients": clients,
        "wall_s": round(wall_s, 2),
        "requests": n,
        "requests_per_s": round(n / wall_s, 1),
        "latency_p50_ms": pct_ms(all_s, 50),
        "latency_p99_ms": pct_ms(all_s, 99),
        "by_request": {
            op: {"requests": len(v), "p50_ms": pct_ms(v, 50), "p99_ms": pct_ms(v, 99)}
            for op, v in load.latency_s.items()
        },
        "errors": len(load.errors),
        "first_errors": load.errors[:5],
        "accepted_walks": len(load.walk_ids),
        "stored_walks": len(stored_walks),
        "accepted_maps": len(load.map_ids),
        "stored_maps": len(stored_maps),
        "stored_equal_accepted": stored_walks == set(load.walk_ids) and stored_maps == set(load.map_ids),
    }


def _fresh_postgres(admin_url: str) -> tuple[str, callable]:
    """A new empty database on the server of ``admin_url`` and the function that drops it."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    name = f"feetslam_load_{os.getpid()}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f"DROP DATABASE IF EXISTS {name}"))
        conn.execute(text(f"CREATE DATABASE {name}"))

    def drop():
        with admin.connect() as conn:
            conn.execute(text(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
        admin.dispose()

    return make_url(admin_url).set(database=name).render_as_string(hide_password=False), drop


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--max-requests", type=int, default=1_000_000)
    ap.add_argument("--backends", default="sqlite,postgres")
    ap.add_argument("--postgres-admin-url", default="postgresql+psycopg://postgres@127.0.0.1:5432/postgres")
    args = ap.parse_args()
    reports = []
    for backend in args.backends.split(","):
        if backend == "sqlite":
            with tempfile.TemporaryDirectory() as tmp:
                url = f"sqlite:///{tmp}/load.db"
                reports.append(run_backend(url, args.duration_s, args.clients, args.max_requests))
        elif backend == "postgres":
            url, drop = _fresh_postgres(args.postgres_admin_url)
            try:
                reports.append(run_backend(url, args.duration_s, args.clients, args.max_requests))
            finally:
                drop()
        else:
            raise SystemExit(f"unknown backend {backend!r} (sqlite, postgres)")
    print(json.dumps(reports, indent=2))
    return 0 if all(r["errors"] == 0 and r["stored_equal_accepted"] for r in reports) else 1


if __name__ == "__main__":
    sys.exit(main())
