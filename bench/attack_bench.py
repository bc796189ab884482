"""Attack bench: 8 normal clients against a real `feetslam serve` (SQLite, one embedded worker), first
alone, then beside an attack mix for --attack-s seconds: deeply nested JSON (map body, walk file, job
params), 50 MB uploads, hex-entropies pages of a 10^5-hexagon map, slow clients (trickled heads and
stalled bodies) and cancel storms (FootSLAM and fine-step align jobs posted and cancelled at once).

Prints: responses with status 5xx (must be 0), /healthz p50/p99 and the normal clients' p50/p99 without
and with the attack (their ratio), the peak RSS of the worker and of the API process, and the
statuses the attackers got.

    .venv/bin/python bench/attack_bench.py [--attack-s 60] [--baseline-s 20] [--clients 8]

Normal clients are raw asyncio HTTP/1.1 keep-alive connections (little CPU for the load generator):
GET /v1/maps/{id}/entropy, GET /v1/walks, POST /v1/maps/entropy, a small walk upload, with 50 ms
between requests. Everything runs on loopback, in a temporary folder removed afterwards.

The attackers run in a process of their own at niceness 10 (``--attacker-nice``): on the internet their
CPU is not the server's, and in the measuring process their 50 MB bodies would delay the normal
clients' clocks, not the server. The server's processes run at their defaults (the worker and the
parsing pool niced by the settings ``worker_nice`` and ``cpu_nice``).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import multiprocessing
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import httpx
import numpy as np
from _http import read_response

from app.cli.serve import KEY_LINE_PREFIX
from app.engine import transition_map as tm
from app.engine.transition_map import TransitionMap
from app.web.samples import disc_map

REPO = Path(__file__).resolve().parents[1]
BOUNDARY = "feetslamattackbench"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _request(method: str, path: str, key: str, body: bytes = b"", ctype: str | None = None) -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: Bearer {key}\r\n"
    if ctype:
        head += f"Content-Type: {ctype}\r\n"
    if body or method in ("POST", "PUT"):
        head += f"Content-Length: {len(body)}\r\n"
    return (head + "\r\n").encode() + body


def _multipart(fields: dict[str, str], filename: str, content: bytes) -> bytes:
    out = b""
    for name, value in fields.items():
        out += f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n{value}\r\n'.encode()
    out += (
        f'--{BOUNDARY}\r\nContent-Disposition: form-data; name="file"; filename="{filename}"\r\n\r\n'
    ).encode()
    return out + content + f"\r\n--{BOUNDARY}--\r\n".encode()


def _walk_csv(rng: np.random.Generator, n: int) -> bytes:
    heading = np.cumsum(rng.normal(0.0, 0.3, n))
    steps = 0.7 * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    return ("dx_m,dy_m\n" + "".join(f"{dx:.5f},{dy:.5f}\n" for dx, dy in steps)).encode()


class Stats:
    def __init__(self) -> None:
        self.latency_s: dict[str, list[float]] = {}
        self.statuses: dict[str, Counter] = {}
        self.server_errors: list[str] = []

    def record(self, who: str, status: int, seconds: float | None, body: bytes = b"") -> None:
        self.statuses.setdefault(who, Counter())[status] += 1
        if seconds is not None:
            self.latency_s.setdefault(who, []).append(seconds)
        if status >= 500:
            self.server_errors.append(f"{who}: {status} {body[:200]!r}")


async def _exchange(raw: bytes, port: int, timeout_s: float = 120.0) -> tuple[int, bytes]:
    """One request on its own connection: (status, body); status 0 if the server closed it."""
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    try:
        writer.write(raw)
        await writer.drain()
        status, body = await asyncio.wait_for(read_response(reader), timeout_s)
        return (int(status.split()[1]) if status else 0), body
    except (ConnectionError, asyncio.IncompleteReadError):
        return 0, b""
    finally:
        writer.close()


class Server:
    def __init__(self, folder: Path):
        self.folder = folder
        self.port = _free_port()
        self.log = folder / "serve.log"
        env = dict(os.environ, FEETSLAM_DATABASE_URL=f"sqlite:///{folder / 'attack.db'}")
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "app", "serve", "--port", str(self.port), "--workers", "1"],
                cwd=REPO,
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        deadline = time.monotonic() + 180
        while True:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the server did not start: {self.log.read_text()[-2000:]}")
            try:
                if httpx.get(f"http://127.0.0.1:{self.port}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.1)
        line = next(x for x in self.log.read_text().splitlines() if x.startswith(KEY_LINE_PREFIX))
        self.key = line[len(KEY_LINE_PREFIX) :].strip()
        self.http = httpx.Client(
            base_url=f"http://127.0.0.1:{self.port}",
            headers={"Authorization": f"Bearer {self.key}"},
            timeout=300,
        )

    def peak_rss_mib(self) -> dict[str, float]:
        """VmHWM (peak resident memory) of the API process and of each of its children (the worker,
        the parsing pool)."""
        out = {"api": _vmhwm_mib(self.proc.pid)}
        for pid, name in self._children():
            out[f"{name} {pid}"] = _vmhwm_mib(pid)
        return out

    def cpu_s(self) -> dict[str, float]:
        """CPU seconds (user + system) used so far by the API process and each of its children."""
        out = {"api": _cpu_s(self.proc.pid)}
        for pid, name in self._children():
            out[f"{name} {pid}"] = _cpu_s(pid)
        return out

    def _children(self) -> list[tuple[int, str]]:
        kids = subprocess.run(
            ["pgrep", "-P", str(self.proc.pid)], capture_output=True, text=True
        ).stdout.split()
        out = []
        for pid in kids:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            out.append((int(pid), "worker" if " worker " in cmd + " " else "pool"))
        return out

    def stop(self) -> None:
        self.http.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime


def _vmhwm_mib(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except FileNotFoundError:
        pass
    return float("nan")


NORMAL_OPS = ("GET map entropy", "GET walks", "POST maps/entropy", "POST walk")


async def normal_client(srv: Server, stats: Stats, who: str, stop_at: float, site: int, map_ids, seed: int):
    rng = np.random.default_rng(seed)
    reader, writer = await asyncio.open_connection("127.0.0.1", srv.port)
    small_walk = _walk_csv(rng, 80)
    try:
        while time.perf_counter() < stop_at:
            op = rng.choice(4, p=[0.4, 0.2, 0.2, 0.2])
            if op == 0:
                raw = _request("GET", f"/v1/maps/{map_ids[int(rng.integers(len(map_ids)))]}/entropy", srv.key)
            elif op == 1:
                raw = _request("GET", "/v1/walks?limit=10", srv.key)
            elif op == 2:
                body = json.dumps(
                    {"map_ids": [int(m) for m in rng.choice(map_ids, 2, replace=False)]}
                ).encode()
                raw = _request("POST", "/v1/maps/entropy", srv.key, body, "application/json")
            else:
                body = _multipart({"site_id": str(site)}, "w.csv", small_walk)
                raw = _request(
                    "POST", "/v1/walks", srv.key, body, f"multipart/form-data; boundary={BOUNDARY}"
                )
            t0 = time.perf_counter()
            writer.write(raw)
            status, body = await read_response(reader)
            seconds = time.perf_counter() - t0
            stats.record(who, int(status.split()[1]), seconds, body)
            stats.latency_s.setdefault(f"{who}:{NORMAL_OPS[op]}", []).append(seconds)
            await asyncio.sleep(0.05)
    finally:
        writer.close()


async def health_poller(srv: Server, stats: Stats, stop_at: float):
    reader, writer = await asyncio.open_connection("127.0.0.1", srv.port)
    try:
        while time.perf_counter() < stop_at:
            t0 = time.perf_counter()
            writer.write(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
            status, body = await read_response(reader)
            stats.record("healthz", int(status.split()[1]), time.perf_counter() - t0, body)
            await asyncio.sleep(0.05)
    finally:
        writer.close()


async def attack_nested(srv: Target, stats: Stats, stop_at: float, site: int):
    deep = b"[" * 200_000 + b"]" * 200_000
    hexmap = b'{"format":"feetslam-hexmap","version":1,"hex_radius_m":0.5,"alpha":0.8,"hexes":' + deep + b"}"
    bodies = [
        _request("POST", f"/v1/maps?site_id={site}", srv.key, hexmap, "application/json"),
        _request(
            "POST",
            "/v1/walks",
            srv.key,
            _multipart({"site_id": str(site)}, "w.json", b'{"steps":' + deep + b"}"),
            f"multipart/form-data; boundary={BOUNDARY}",
        ),
        _request(
            "POST",
            "/v1/jobs",
            srv.key,
            b'{"kind":"footslam","walk_id":1,"params":{"alpha":' + deep + b"}}",
            "application/json",
        ),
    ]
    i = 0
    while time.perf_counter() < stop_at:
        status, body = await _exchange(bodies[i % 3], srv.port)
        stats.record("nested-json", status, None, body)
        i += 1


async def attack_big_uploads(srv: Target, stats: Stats, stop_at: float, site: int, big: bytes):
    raw = _request("POST", f"/v1/maps?site_id={site}", srv.key, big, "application/json")
    while time.perf_counter() < stop_at:
        status, body = await _exchange(raw, srv.port)
        stats.record("50MB-upload", status, None, body)


async def attack_hex_entropies(srv: Target, stats: Stats, stop_at: float, map_id: int):
    offset = 0
    while time.perf_counter() < stop_at:
        raw = _request("GET", f"/v1/maps/{map_id}/hex-entropies?limit=50000&offset={offset}", srv.key)
        status, body = await _exchange(raw, srv.port)
        stats.record("hex-entropies-1e5", status, None, body)
        offset = (offset + 50_000) % 100_000


async def attack_slow(srv: Target, stats: Stats, stop_at: float, n: int = 20):
    async def trickle_head():
        while time.perf_counter() < stop_at:
            reader, writer = await asyncio.open_connection("127.0.0.1", srv.port)
            t0 = time.perf_counter()
            try:
                for byte in b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 1000:
                    writer.write(bytes([byte]))
                    await writer.drain()
                    await asyncio.sleep(0.5)
                    if time.perf_counter() > stop_at:
                        break
                # the attack ended first (under the header timeout), or the head came through uncut
                over = time.perf_counter() > stop_at
                stats.record("slow-head-at-end" if over else "slow-head-uncut", 0, None)
            except ConnectionError:
                stats.record("slow-head-cut", 0, time.perf_counter() - t0)
            finally:
                writer.close()

    async def stalled_body():
        while time.perf_counter() < stop_at:
            body = json.dumps({"name": "slow"}).encode()
            raw = _request("POST", "/v1/sites", srv.key, body, "application/json")
            reader, writer = await asyncio.open_connection("127.0.0.1", srv.port)
            try:
                writer.write(raw[: len(raw) - len(body) + 3])
                await writer.drain()
                status, rbody = await asyncio.wait_for(read_response(reader), 120)
                stats.record("stalled-body", int(status.split()[1]) if status else 0, None, rbody)
            except (ConnectionError, asyncio.IncompleteReadError):
                stats.record("stalled-body", 0, None)
            finally:
                writer.close()

    await asyncio.gather(*(trickle_head() for _ in range(n // 2)), *(stalled_body() for _ in range(n // 2)))


async def attack_cancel_storm(srv: Target, stats: Stats, stop_at: float, walk_id: int, map_ids):
    jobs = [
        {"kind": "footslam", "walk_id": walk_id, "params": {"n_particles": 20000}},
        {
            "kind": "align",
            "map_id": int(map_ids[0]),
            "reference_map_id": int(map_ids[1]),
            "params": {"rotation_step_deg": 0.5},
        },
    ]
    i = 0
    while time.perf_counter() < stop_at:
        raw = _request("POST", "/v1/jobs", srv.key, json.dumps(jobs[i % 2]).encode(), "application/json")
        status, body = await _exchange(raw, srv.port)
        stats.record("job-post", status, None, body)
        if status in (201, 202):
            job_id = json.loads(body)["id"]
            await asyncio.sleep(float(np.random.default_rng(i).uniform(0.0, 1.5)))
            status, body = await _exchange(_request("POST", f"/v1/jobs/{job_id}/cancel", srv.key), srv.port)
            stats.record("job-cancel", status, None, body)
        i += 1


@dataclasses.dataclass(frozen=True)
class Target:
    """What an attacker in another process needs of the server."""

    port: int
    key: str


def _attack_process(
    target: Target, start_wall: float, seconds: float, site, map_ids, big_id, walk_id
) -> Stats:
    """In the attackers' process: wait for ``start_wall`` (time.time()), attack for ``seconds``."""
    rows = [{"q": q, "r": 0, "counts": [0] * 6} for q in range(0, 1_900_000, 2)]
    big_upload = json.dumps(
        {"format": "feetslam-hexmap", "version": 1, "hex_radius_m": 0.5, "alpha": 0.8, "hexes": rows}
    ).encode()
    stats = Stats()
    time.sleep(max(0.0, start_wall - time.time()))
    stop_at = time.perf_counter() + seconds

    async def attack():
        await asyncio.gather(
            attack_nested(target, stats, stop_at, site),
            attack_big_uploads(target, stats, stop_at, site, big_upload),
            attack_hex_entropies(target, stats, stop_at, big_id),
            attack_slow(target, stats, stop_at),
            attack_cancel_storm(target, stats, stop_at, walk_id, map_ids),
        )

    asyncio.run(attack())
    return stats


def _pct(values, q) -> float:
    return float(np.percentile(values, q)) * 1000 if values else float("nan")


def _setup(srv: Server, rng: np.random.Generator) -> tuple[int, list[int], int, int]:
    site = srv.http.post("/v1/sites", json={"name": "attack"}).json()["id"]
    map_ids = []
    for _ in range(6):
        heading = np.cumsum(rng.normal(0, 0.3, 300))
        xy = np.vstack([[0, 0], np.cumsum(0.7 * np.stack([np.cos(heading), np.sin(heading)], 1), 0)])
        body = tm.dumps(TransitionMap.from_path(xy))
        r = srv.http.post(
            f"/v1/maps?site_id={site}", content=body, headers={"content-type": "application/json"}
        )
        map_ids.append(r.json()["id"])
    big = disc_map(100_000, rng)
    r = srv.http.post(
        f"/v1/maps?site_id={site}", content=tm.dumps(big), headers={"content-type": "application/json"}
    )
    assert r.status_code == 201, r.text
    big_id = r.json()["id"]
    files = {"file": ("walk.csv", _walk_csv(rng, 1500))}
    walk_id = srv.http.post("/v1/walks", data={"site_id": site}, files=files).json()["id"]
    return site, map_ids, big_id, walk_id


async def _phase(srv, stats, seconds, clients, site, map_ids):
    stop_at = time.perf_counter() + seconds
    tasks = [normal_client(srv, stats, "normal", stop_at, site, map_ids, 100 + c) for c in range(clients)]
    tasks.append(health_poller(srv, stats, stop_at))
    await asyncio.gather(*tasks)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--attack-s", type=float, default=60.0)
    ap.add_argument("--baseline-s", type=float, default=20.0)
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--attacker-nice", type=int, default=10, help="niceness of the attackers' process")
    args = ap.parse_args()
    rng = np.random.default_rng(20261217)
    attackers = ProcessPoolExecutor(
        1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=os.nice,
        initargs=(args.attacker_nice,),
    )
    with tempfile.TemporaryDirectory(prefix="feetslam-attack-") as folder, attackers:
        srv = Server(Path(folder))
        try:
            site, map_ids, big_id, walk_id = _setup(srv, rng)
            time.sleep(3)
            base = Stats()
            cpu0 = srv.cpu_s()
            asyncio.run(_phase(srv, base, args.baseline_s, args.clients, site, map_ids))
            cpu1 = srv.cpu_s()
            start_wall = time.time() + 10.0  # the attackers' process starts and builds its bodies first
            target = Target(srv.port, srv.key)
            attack = attackers.submit(
                _attack_process, target, start_wall, args.attack_s, site, map_ids, big_id, walk_id
            )
            time.sleep(max(0.0, start_wall - time.time()))
            under = Stats()
            cpu2 = srv.cpu_s()
            asyncio.run(_phase(srv, under, args.attack_s, args.clients, site, map_ids))
            cpu3 = srv.cpu_s()
            attacked = attack.result()
            under.server_errors += attacked.server_errors
            under.statuses.update(attacked.statuses)
            under.latency_s.update(attacked.latency_s)
            rss = srv.peak_rss_mib()
            log_tail = srv.log.read_text()[-3000:]
        finally:
            srv.stop()
    errors = base.server_errors + under.server_errors
    print(f"5xx responses: {len(errors)}" + "".join(f"\n  {e}" for e in errors[:10]))
    for who in ("healthz", "normal"):
        b, a = base.latency_s.get(who, []), under.latency_s.get(who, [])
        print(
            f"{who}: without attack p50 {_pct(b, 50):.1f} ms p99 {_pct(b, 99):.1f} ms ({len(b)} requests); "
            f"under attack p50 {_pct(a, 50):.1f} ms p99 {_pct(a, 99):.1f} ms ({len(a)} requests); "
            f"p99 ratio {_pct(a, 99) / _pct(b, 99):.2f}"
        )
    for op in NORMAL_OPS:
        b, a = base.latency_s.get(f"normal:{op}", []), under.latency_s.get(f"normal:{op}", [])
        print(f"  {op}: p99 {_pct(b, 99):.1f} ms without attack, {_pct(a, 99):.1f} ms under attack")
    print(
        "CPU share of one core, without attack / under attack: "
        + ", ".join(
            f"{k} {(cpu1[k] - cpu0.get(k, 0.0)) / args.baseline_s:.0%} / "
            f"{(cpu3.get(k, float('nan')) - cpu2.get(k, 0.0)) / args.attack_s:.0%}"
            for k in cpu1
        )
    )
    print("peak RSS (MiB): " + ", ".join(f"{k} {v:.0f}" for k, v in rss.items()))
    for who, counts in sorted(under.statuses.items()):
        if who not in ("healthz", "normal") and not who.startswith("normal:"):
            print(f"  {who}: " + ", ".join(f"{s}x{n}" for s, n in sorted(counts.items())))
    cut = under.latency_s.get("slow-head-cut", [])
    if cut:
        print(f"  trickled heads cut off after {np.median(cut):.1f} s (median)")
    if errors:
        print(log_tail, file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
