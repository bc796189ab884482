"""Benchmark: sustained requests/s and p50/p99 latency of GET /v1/maps/{id}/entropy on a 10,000-hexagon
map with 32 concurrent keep-alive clients, against a real `feetslam serve` process on 127.0.0.1.

    .venv/bin/python bench/api_bench.py [--clients 32] [--duration-s 10] [--hexes 10000]

The clients are raw asyncio HTTP/1.1 connections (no client library), so that on a 2-core machine the
load generator takes as little CPU from the server as possible; every request carries the admin key
the server printed (the key check is part of the measured path). Traffic goes to loopback only; the
run is bounded by --duration-s and --max-requests and stops by itself.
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

if __package__:  # imported as bench.api_bench (python -m bench.api_bench)
    from ._http import read_response
else:  # run as a script: bench/, the script's directory, is first on sys.path
    from _http import read_response

REPO = Path(__file__).resolve().parents[1]


def block_map(n_hexes: int, rng: np.random.Generator) -> TransitionMap:
    """A map of exactly ``n_hexes`` hexagons (a side x side block of axial coordinates, trimmed) with
    random symmetric fractional counts on the edges between them."""
    side = int(np.ceil(np.sqrt(n_hexes)))
    q, r = np.divmod(np.arange(n_hexes), side)
    keys = set(zip(q.tolist(), r.tolist(), strict=True))
    src_q, src_r, src_k = [], [], []
    offsets = {0: (1, 0), 1: (0, 1), 2: (-1, 1)}
    for k, (dq, dr) in offsets.items():
        inside = np.array([(a + dq, b + dr) in keys for a, b in zip(q, r, strict=True)])
        src_q.append(q[inside])
        src_r.append(r[inside])
        src_k.append(np.full(inside.sum(), k))
    q_e, r_e, k_e = (np.concatenate(x) for x in (src_q, src_r, src_k))
    keep = rng.random(len(q_e)) < 0.6
    weights = rng.gamma(1.5, 2.0, keep.sum())
    tmap = TransitionMap.from_crossings(q_e[keep], r_e[keep], k_e[keep], weights)
    tmap = tmap.with_hexes(np.stack([q, r], axis=1))
    assert tmap.n_hexes == n_hexes
    return tmap


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _client(host, port, path, key, stop_at, budget, latencies, errors):
    reader, writer = await asyncio.open_connection(host, port)
    request = f"GET {path} HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {key}\r\n\r\n".encode()
    try:
        while time.perf_counter() < stop_at and budget[0] > 0:
            budget[0] -= 1
            t0 = time.perf_counter()
            writer.write(request)
            status, body = await read_response(reader)
            latencies.append(time.perf_counter() - t0)
            if not status.startswith(b"HTTP/1.1 200") or not body.startswith(b'{"map_id"'):
                errors.append(status.decode(errors="replace").strip())
    finally:
        writer.close()


async def _load(host, port, path, key, clients, duration_s, max_requests):
    latencies: list[float] = []
    errors: list[str] = []
    budget = [max_requests]
    stop_at = time.perf_counter() + duration_s
    t0 = time.perf_counter()
    await asyncio.gather(
        *(_client(host, port, path, key, stop_at, budget, latencies, errors) for _ in range(clients))
    )
    return latencies, errors, time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=32)
    ap.add_argument("--duration-s", type=float, default=10.0)
    ap.add_argument("--warmup-s", type=float, default=2.0)
    ap.add_argument("--hexes", type=int, default=10_000)
    ap.add_argument("--max-requests", type=int, default=200_000)
    ap.add_argument("--units", default="bits")
    args = ap.parse_args()

    import httpx

    rng = np.random.default_rng(2026)
    tmap = block_map(args.hexes, rng)
    with tempfile.TemporaryDirectory() as tmp:
        port = _free_port()
        env = dict(os.environ, FEETSLAM_DATABASE_URL=f"sqlite:///{tmp}/bench.db")
        log = Path(tmp) / "serve.log"
        with open(log, "wb") as out:
            server = subprocess.Popen(
                [sys.executable, "-m", "app", "serve", "--port", str(port), "--workers", "0"],
                cwd=REPO,
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        try:
            base = f"http://127.0.0.1:{port}"
            for _ in range(300):
                try:
                    if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.1)
            key_line = next(x for x in log.read_text().splitlines() if x.startswith(KEY_LINE_PREFIX))
            key = key_line[len(KEY_LINE_PREFIX) :].strip()
            auth = {"Authorization": f"Bearer {key}"}
            t0 = time.perf_counter()
            r = httpx.post(
                f"{base}/v1/maps",
                content=tm.dumps(tmap),
                headers={"content-type": "application/json"} | auth,
                timeout=60,
            )
            r.raise_for_status()
            upload_s = time.perf_counter() - t0
            map_id = r.json()["id"]
            path = f"/v1/maps/{map_id}/entropy?units={args.units}"
            figures = httpx.get(base + path, headers=auth).json()
            asyncio.run(_load("127.0.0.1", port, path, key, args.clients, args.warmup_s, args.max_requests))
            lat, errors, wall_s = asyncio.run(
                _load("127.0.0.1", port, path, key, args.clients, args.duration_s, args.max_requests)
            )
        finally:
            server.terminate()
            server.wait(30)
    lat_ms = np.array(lat) * 1e3
    report = {
        "endpoint": "GET /v1/maps/{id}/entropy",
        "map_hexes": tmap.n_hexes,
        "figures": figures,
        "upload_and_figures_s": round(upload_s, 3),
        "clients": args.clients,
        "requests": len(lat),
        "errors": len(errors),
        "wall_s": round(wall_s, 3),
        "requests_per_s": round(len(lat) / wall_s, 1),
        "latency_p50_ms": round(float(np.percentile(lat_ms, 50)), 2),
        "latency_p99_ms": round(float(np.percentile(lat_ms, 99)), 2),
        "latency_max_ms": round(float(lat_ms.max()), 2),
    }
    print(json.dumps(report, indent=2))
    return 0 if not errors else 1


if __name__ == "__main__":
    sys.exit(main())
