"""End to end: the real `feetslam serve` and `feetslam worker` processes, driven over HTTP with httpx.

A simulated walk goes through a FootSLAM job to a map whose entropy matches `feetslam entropy`; a worker
killed with SIGKILL mid-job is replaced and the job finishes once with one result; a server restart
loses nothing. The first `serve` on a fresh database prints a global admin key, which the tests use.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.cli.serve import KEY_LINE_PREFIX
from app.engine.sim import simulate_office
from app.engine.walk_files import walk_to_csv
from tests import speed
from tests.helpers import random_walk_steps, steps_csv

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(240)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Processes:
    """Starts feetslam processes on one SQLite database and always stops them (only these, by pid)."""

    def __init__(self, tmp_path: Path):
        self.db_url = f"sqlite:///{tmp_path / 'var' / 'feetslam.db'}"
        self.env = dict(
            os.environ,
            FEETSLAM_DATABASE_URL=self.db_url,
            FEETSLAM_LEASE_S="2",
            FEETSLAM_HEARTBEAT_S="0.2",
            FEETSLAM_POLL_INTERVAL_S="0.1",
        )
        self.tmp_path = tmp_path
        self.procs: list[subprocess.Popen] = []
        self.base_url = ""
        self.key = ""

    def spawn(self, *args: str, log: str) -> subprocess.Popen:
        out = open(self.tmp_path / log, "ab")  # noqa: SIM115 - closed with the process
        p = subprocess.Popen(
            [sys.executable, "-m", "app", *args], cwd=REPO, env=self.env, stdout=out, stderr=out
        )
        self.procs.append(p)
        return p

    def serve(self, workers: int) -> subprocess.Popen:
        port = _free_port()
        self.base_url = f"http://127.0.0.1:{port}"
        p = self.spawn("serve", "--port", str(port), "--workers", str(workers), log="serve.log")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            assert p.poll() is None, (self.tmp_path / "serve.log").read_text()
            try:
                if httpx.get(f"{self.base_url}/healthz", timeout=1).status_code == 200:
                    self._read_key()
                    return p
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise AssertionError("server did not come up")

    def _read_key(self) -> None:
        """The admin key printed by the first `serve` (later ones print none: the database has keys)."""
        for line in (self.tmp_path / "serve.log").read_text().splitlines():
            if line.startswith(KEY_LINE_PREFIX):
                self.key = line[len(KEY_LINE_PREFIX) :].strip()

    def client(self) -> httpx.Client:
        return httpx.Client(
            base_url=self.base_url, timeout=30, headers={"Authorization": f"Bearer {self.key}"}
        )

    def stop(self, p: subprocess.Popen, sig=signal.SIGTERM) -> int:
        if p.poll() is None:
            p.send_signal(sig)
        return p.wait(30)

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)


@pytest.fixture
def procs(tmp_path):
    ps = Processes(tmp_path)
    yield ps
    ps.close()


def _wait_job(client: httpx.Client, job_id: int, until, timeout_s: float = 180.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if until(job):
            return job
        assert job["status"] not in ("failed", "cancelled"), job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not get there: {job}")


def _cli_entropy(path: Path, units: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-m", "app", "entropy", "--json", "--units", units, str(path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout)


def test_simulated_walk_to_map_entropy_matches_the_cli(procs, tmp_path):
    procs.serve(workers=1)
    first_line = (procs.tmp_path / "serve.log").read_text().splitlines()[0]
    assert first_line.startswith(f"feetslam serving on {procs.base_url} ") and "1 worker(s)" in first_line
    assert procs.key.startswith("fs_")
    assert httpx.get(f"{procs.base_url}/v1/sites").status_code == 401  # nothing without a key
    walk = simulate_office(250, seed=11).walkers[0].walk
    with procs.client() as client:
        assert client.get("/v1/keys/current").json() == {
            "id": procs.key[3:15],
            "site_id": None,
            "role": "admin",
        }
        site = client.post("/v1/sites", json={"name": "office"}).json()["id"]
        r = client.post(
            "/v1/walks", data={"site_id": site}, files={"file": ("office.csv", walk_to_csv(walk), "text/csv")}
        )
        assert r.status_code == 201 and r.json()["n_steps"] == 250
        assert r.json()["length_m"] == pytest.approx(walk.length_m, rel=1e-12)
        job = client.post(
            "/v1/jobs",
            json={"kind": "footslam", "walk_id": r.json()["id"], "params": {"n_particles": 100}, "seed": 3},
        ).json()
        done = _wait_job(client, job["id"], lambda j: j["status"] == "succeeded")
        map_id = done["result"]["maps"]["accumulated"]
        map_file = tmp_path / "accumulated.json"
        map_file.write_bytes(client.get(f"/v1/maps/{map_id}/file").content)
        for units in ("bits", "nats"):
            api = client.get(f"/v1/maps/{map_id}/entropy", params={"units": units}).json()
            cli = _cli_entropy(map_file, units)
            assert {k: api[k] for k in cli} == cli  # the very same numbers
        path = client.get(f"/v1/jobs/{job['id']}/path").json()
        assert len(path["x_m"]) == 251


def test_sigkilled_worker_is_replaced_and_the_job_finishes_once_and_restart_loses_nothing(procs):
    server = procs.serve(workers=0)
    rng = np.random.default_rng(5)
    with procs.client() as client:
        site = client.post("/v1/sites", json={"name": "lab"}).json()["id"]
        csv = steps_csv(random_walk_steps(rng, 800))
        walk_id = client.post("/v1/walks", data={"site_id": site}, files={"file": ("w.csv", csv)}).json()[
            "id"
        ]
        job = client.post(
            "/v1/jobs",
            json={"kind": "footslam", "walk_id": walk_id, "params": {"n_particles": 200}, "seed": 1},
        ).json()
        first = procs.spawn("worker", log="worker-a.log")
        running = _wait_job(client, job["id"], lambda j: j["status"] == "running" and j["progress"] >= 0.15)
        assert running["attempts"] == 1
        first.send_signal(signal.SIGKILL)
        first.wait(10)
        stalled = client.get(f"/v1/jobs/{job['id']}").json()
        assert stalled["status"] == "running" and stalled["progress"] < 1.0
        procs.spawn("worker", log="worker-b.log")
        done = _wait_job(client, job["id"], lambda j: j["status"] == "succeeded")
        assert done["attempts"] == 2 and done["error"] is None
        maps = client.get("/v1/maps", params={"job_id": job["id"]}).json()
        assert maps["total"] == 2 and {m["role"] for m in maps["items"]} == {"accumulated", "best"}
        assert sorted(done["result"]["maps"].values()) == sorted(m["id"] for m in maps["items"])
        before = {
            p: client.get(p).json()
            for p in (
                f"/v1/jobs/{job['id']}",
                f"/v1/jobs/{job['id']}/path",
                f"/v1/jobs/{job['id']}/entropy-series",
                "/v1/maps",
                "/v1/walks",
                "/v1/sites",
                f"/v1/maps/{done['result']['maps']['best']}/entropy",
            )
        }
    assert procs.stop(server) == 0
    key = procs.key
    procs.serve(workers=0)
    assert KEY_LINE_PREFIX not in (procs.tmp_path / "serve.log").read_text().split("feetslam serving on")[-1]
    assert procs.key == key  # no second key: the database has one
    with procs.client() as client:
        after = {p: client.get(p).json() for p in before}
    assert after == before


def _children_of(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    return [int(x) for x in out.stdout.split()]


def _workers_of(pid: int) -> list[int]:
    """The embedded `feetslam worker` processes of server ``pid`` (its other children are the CPU
    pool's processes)."""
    return [c for c in _children_of(pid) if " worker " in _cmdline(c) + " "]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except FileNotFoundError:
        return ""


@pytest.mark.exclusive  # 15 s for the orphans to notice: alone on the machine under pytest-xdist
def test_embedded_workers_and_pool_stop_with_the_server_even_when_it_is_killed(procs):
    server = procs.serve(workers=2)
    deadline = time.monotonic() + 30
    while len(children := _children_of(server.pid)) < 5:  # 2 workers, 2 pool processes, their tracker
        assert time.monotonic() < deadline, children
        time.sleep(0.1)
    assert len(_workers_of(server.pid)) == 2
    server.send_signal(signal.SIGKILL)
    server.wait(10)
    deadline = time.monotonic() + 15
    alive = children
    try:
        while alive and time.monotonic() < deadline:  # orphans notice their parent is gone (--parent-pid)
            time.sleep(0.2)
            alive = [w for w in children if _state(w) != "gone" and "zombie" not in _state(w)]
        assert alive == []
    finally:
        for w in alive:  # only if the test failed: do not leave our own processes behind
            os.kill(w, signal.SIGKILL)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].splitlines()[0].lower()
    except (FileNotFoundError, IndexError):
        return "gone"


def test_serve_restarts_a_killed_worker_and_healthz_reports_the_queue(procs):
    server = procs.serve(workers=1)
    deadline = time.monotonic() + 30
    while httpx.get(f"{procs.base_url}/healthz").json()["queue"]["live_workers"] != 1:
        assert time.monotonic() < deadline, "the embedded worker never sent a heartbeat"
        time.sleep(0.1)
    (first,) = _workers_of(server.pid)
    os.kill(first, signal.SIGKILL)
    deadline = time.monotonic() + 30
    while True:  # serve notices (within ~1 s) and starts a new worker
        children = [c for c in _workers_of(server.pid) if "zombie" not in _state(c)]
        if children and children != [first]:
            break
        assert time.monotonic() < deadline, (procs.tmp_path / "serve.log").read_text()
        time.sleep(0.1)
    assert (
        f"worker pid {first} exited with code -9; restarting it" in (procs.tmp_path / "serve.log").read_text()
    )
    with procs.client() as client:  # the new worker runs jobs
        site = client.post("/v1/sites", json={"name": "after the kill"}).json()["id"]
        csv = steps_csv(random_walk_steps(np.random.default_rng(2), 50))
        walk = client.post("/v1/walks", data={"site_id": site}, files={"file": ("w.csv", csv)}).json()["id"]
        job = client.post(
            "/v1/jobs", json={"kind": "footslam", "walk_id": walk, "params": {"n_particles": 50}}
        )
        _wait_job(client, job.json()["id"], lambda j: j["status"] == "succeeded")
    health = httpx.get(f"{procs.base_url}/healthz")
    assert health.status_code == 200 and health.json()["queue"]["live_workers"] == 1


def test_healthz_is_503_when_jobs_wait_and_no_worker_lives(procs):
    procs.serve(workers=0)
    with procs.client() as client:
        site = client.post("/v1/sites", json={"name": "no workers"}).json()["id"]
        csv = steps_csv(random_walk_steps(np.random.default_rng(3), 50))
        walk = client.post("/v1/walks", data={"site_id": site}, files={"file": ("w.csv", csv)}).json()["id"]
        client.post("/v1/jobs", json={"kind": "footslam", "walk_id": walk, "params": {"n_particles": 50}})
        time.sleep(1.3)  # past the 1 s for which /healthz answers from its last probe
    r = httpx.get(f"{procs.base_url}/healthz")
    assert r.status_code == 503, r.text
    body = r.json()
    assert (
        body["status"] == "no-worker" and body["queue"]["queued"] == 1 and body["queue"]["live_workers"] == 0
    )
    assert body["queue"]["oldest_queued_age_s"] >= 0.3
    procs.spawn("worker", log="worker.log")
    deadline = time.monotonic() + 60
    while httpx.get(f"{procs.base_url}/healthz").status_code != 200:
        assert time.monotonic() < deadline
        time.sleep(0.1)


@pytest.mark.exclusive  # latency percentiles: alone on the machine under pytest-xdist
def test_healthz_stays_fast_while_a_50_mb_upload_is_parsed(procs, tmp_path):
    """Parsing runs in the API's process pool: the event loop keeps answering (it took 2.8 s before).
    The upload comes from another process (curl), so that this one's polls measure only the server."""
    procs.env["FEETSLAM_MAX_UPLOAD_BYTES"] = str(60 * 1024 * 1024)
    procs.serve(workers=0)
    time.sleep(5)  # the API's parsing processes start with it (their imports take the CPU a while)
    rows = [{"q": q, "r": 0, "counts": [0] * 6} for q in range(0, 1_900_000, 2)]
    doc = {"format": "feetslam-hexmap", "version": 1, "hex_radius_m": 0.5, "alpha": 0.8, "hexes": rows}
    big = tmp_path / "big.json"
    big.write_text(json.dumps(doc))
    assert 45e6 < big.stat().st_size < 60e6
    with procs.client() as client:
        site = client.post("/v1/sites", json={"name": "big"}).json()["id"]
    upload = subprocess.Popen(
        ["curl", "-s", "-H", f"Authorization: Bearer {procs.key}", "-H", "Content-Type: application/json"]
        + ["--data-binary", f"@{big}", f"{procs.base_url}/v1/maps?site_id={site}"],
        stdout=subprocess.PIPE,
    )
    latencies = []
    with httpx.Client(base_url=procs.base_url, timeout=10) as health:
        while upload.poll() is None:
            t0 = time.perf_counter()
            assert health.get("/healthz").status_code == 200
            latencies.append(time.perf_counter() - t0)
            time.sleep(0.005)
    answer = json.loads(upload.stdout.read())
    assert answer["status"] == 422 and "FEETSLAM_MAX_MAP_HEXES" in answer["detail"]  # 950,000 hexagons
    assert len(latencies) >= 10  # the polls overlapped the upload and its parsing (0.5-2 s)
    # under 100 ms but for scheduling noise: this 2-core machine also runs curl, the parsing process
    # and the tests (one poll in ~100 took 0.17-0.23 s in quiet runs, none over; it was 2.8 s before;
    # a CI machine running the whole suite ~2x slower saw 0.54 s): 0.5 s on the quiet machine
    worst = sorted(latencies)[-5:]
    budget_s = 0.5 * speed.slowdown()
    assert float(np.percentile(latencies, 95)) < 0.1, worst
    assert max(latencies) < budget_s, (worst, budget_s)
