"""Multi-host fault test: a PostgreSQL server on this host and three `feetslam worker` processes, each in
its own network namespace that reaches the server only over its own veth pair (a private /30, no
other route), share a Turbo FeetSLAM job over 6 walks. In the middle of a round one worker's link is
cut (``ip link set ... down``) and another worker is killed with SIGKILL. The job must still succeed,
every child job's result must be written exactly once, and the result must equal Turbo FeetSLAM run
directly (app.engine.turbo.run_turbo, the same seed) in this process.

The PostgreSQL server is a separate instance (initdb into a temporary folder, run as the postgres
user, listening on 127.0.0.1 and the host ends of the veth pairs only, trust auth for those), stopped
afterwards; the namespaces are deleted even when the test fails. Without root, ``ip netns`` or the
PostgreSQL binaries the test is skipped with the reason printed (it fails instead with
FEETSLAM_REQUIRE_NETNS=1, as scripts/test.sh sets for root).
"""

from __future__ import annotations

import concurrent.futures
import glob
import multiprocessing
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import create_engine, func, select, text

from app.config import Settings
from app.db.migrate import upgrade
from app.db.models import Job, JobArtifact, Map
from app.db.session import engine_for, make_session_factory
from app.engine import transition_map as tm
from app.engine import turbo
from app.engine.sim import simulate_office
from app.engine.walk_files import parse_walk, walk_to_csv
from app.services import keys, scope

REPO = Path(__file__).resolve().parents[2]
# runs long enough (seconds each) that "early in a run" is still true when the fault strikes
N_WALKS, N_STEPS, N_PARTICLES, SEED = 6, 300, 6000, 17
PARAMS = {
    "rounds": 1,
    "final_runs_per_walk": 2,
    "rotation_step_deg": 15.0,
    "max_shift_m": 20.0,
    "footslam": {"n_particles": N_PARTICLES},
}
LEASE_S = 3.0
# exclusive: alone on the machine under pytest-xdist (three workers, leases of 3 s, a 600 s deadline)
pytestmark = [pytest.mark.postgres, pytest.mark.timeout(900), pytest.mark.exclusive]


def _run(*cmd: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, check=check)


def _postgres_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    return Path(found[-1]).parent if found else None


def _unavailable() -> str | None:
    """Why this machine cannot run the test, or None."""
    if os.geteuid() != 0:
        return "the multi-host fault test needs root (ip netns, veth pairs)"
    if shutil.which("ip") is None:
        return "the multi-host fault test needs the ip command (iproute2)"
    if _postgres_bin() is None:
        return "the multi-host fault test needs the PostgreSQL server binaries (/usr/lib/postgresql/*/bin)"
    probe = f"fsprobe{os.getpid()}"
    made = _run("ip", "netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"ip netns is not permitted here: {made.stderr.strip()}"
    _run("ip", "netns", "del", probe, check=False)
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _free_subnet() -> int:
    """A third octet of 10.200.x.0/24 that no interface of this host uses (the /30s are carved from it)."""
    used = _run("ip", "-o", "-4", "addr", "show").stdout
    for third in [(os.getpid() + k) % 250 for k in range(250)]:
        if f"10.200.{third}." not in used:
            return third
    raise RuntimeError("no free 10.200.x.0/24 for the veth pairs")


class Host:
    """A worker 'host': a network namespace joined to this host by one veth pair with a /30 on it."""

    def __init__(self, k: int, third: int):
        tag = f"{os.getpid() % 100000}{k}"
        self.ns = f"fs8ns{tag}"
        self.outer, self.inner = f"fs8h{tag}", f"fs8n{tag}"
        self.host_ip, self.ns_ip = f"10.200.{third}.{4 * k + 1}", f"10.200.{third}.{4 * k + 2}"
        self.made = False

    def create(self) -> None:
        _run("ip", "netns", "add", self.ns)
        self.made = True
        _run("ip", "link", "add", self.outer, "type", "veth", "peer", "name", self.inner)
        _run("ip", "link", "set", self.inner, "netns", self.ns)
        _run("ip", "addr", "add", f"{self.host_ip}/30", "dev", self.outer)
        _run("ip", "link", "set", self.outer, "up")
        _run("ip", "-n", self.ns, "addr", "add", f"{self.ns_ip}/30", "dev", self.inner)
        _run("ip", "-n", self.ns, "link", "set", self.inner, "up")
        _run("ip", "-n", self.ns, "link", "set", "lo", "up")

    def link(self, state: str) -> None:
        _run("ip", "link", "set", self.outer, state)

    def delete(self) -> None:
        if self.made:  # deleting the namespace deletes the veth pair with it
            _run("ip", "netns", "del", self.ns, check=False)
        _run("ip", "link", "del", self.outer, check=False)


class Postgres:
    """A throw-away PostgreSQL server run by the postgres user from a temporary data folder."""

    def __init__(self, folder: Path, listen: list[str], allowed: list[str]):
        self.bin = _postgres_bin()
        self.data = folder / "pgdata"
        self.port = _free_port()
        self.listen, self.allowed = listen, allowed
        self.folder = folder
        self.started = False

    def _as_postgres(self, *cmd: str) -> subprocess.CompletedProcess:
        return _run("runuser", "-u", "postgres", "--", *cmd)

    def start(self) -> None:
        shutil.chown(self.folder, "postgres", "postgres")
        self._as_postgres(str(self.bin / "initdb"), "-D", str(self.data), "-U", "postgres", "-A", "trust")
        with open(self.data / "pg_hba.conf", "w") as hba:  # trust for loopback and the veth /30s only
            hba.write("local all all trust\n")
            for net in ["127.0.0.1/32", *self.allowed]:
                hba.write(f"host all all {net} trust\n")
        options = (
            f"-c listen_addresses='{','.join(self.listen)}' -c port={self.port} "
            f"-c unix_socket_directories='{self.folder}' -c fsync=off -c max_connections=60"
        )
        self._as_postgres(
            str(self.bin / "pg_ctl"), "-D", str(self.data), "-l", str(self.folder / "server.log"),
            "-o", options, "-w", "-t", "60", "start",
        )  # fmt: skip
        self.started = True

    def stop(self) -> None:
        if self.started:
            _run("runuser", "-u", "postgres", "--", str(self.bin / "pg_ctl"), "-D", str(self.data),
                 "-m", "immediate", "-w", "stop", check=False)  # fmt: skip

    def url(self, host: str, database: str = "feetslam") -> str:
        return f"postgresql+psycopg://postgres@{host}:{self.port}/{database}"


@pytest.fixture
def cluster():
    """(postgres, hosts, workers, log folder): three workers, one per namespace, on a fresh database."""
    reason = _unavailable()
    if reason:
        print(reason)
        if os.environ.get("FEETSLAM_REQUIRE_NETNS", "") not in ("", "0"):
            pytest.fail(f"FEETSLAM_REQUIRE_NETNS=1 but {reason}", pytrace=False)
        pytest.skip(reason)
    folder = Path(tempfile.mkdtemp(prefix="feetslam-fault-"))
    third = _free_subnet()
    hosts = [Host(k, third) for k in range(3)]
    pg = Postgres(folder, ["127.0.0.1"] + [h.host_ip for h in hosts], [f"{h.host_ip}/30" for h in hosts])
    workers: list[subprocess.Popen] = []
    try:
        for h in hosts:
            h.create()
        pg.start()
        admin = create_engine(pg.url("127.0.0.1", "postgres"), isolation_level="AUTOCOMMIT")
        with admin.connect() as conn:
            conn.execute(text("CREATE DATABASE feetslam"))
        admin.dispose()
        upgrade(pg.url("127.0.0.1"))
        env = dict(
            os.environ,
            FEETSLAM_LEASE_S=str(LEASE_S),
            FEETSLAM_HEARTBEAT_S="0.3",
            FEETSLAM_POLL_INTERVAL_S="0.2",
            FEETSLAM_DB_CONNECT_TIMEOUT_S="2",
            FEETSLAM_DB_TCP_TIMEOUT_S="3",
            FEETSLAM_DB_IDLE_IN_TRANSACTION_S="5",
            NUMBA_NUM_THREADS="1",  # three workers on a small machine
        )
        for k, h in enumerate(hosts):
            log = open(folder / f"worker-{k}.log", "wb")  # noqa: SIM115 - closed when the test ends
            cmd = ["ip", "netns", "exec", h.ns, sys.executable, "-m", "app", "worker"]
            cmd += ["--database-url", pg.url(h.host_ip)]
            workers.append(subprocess.Popen(cmd, cwd=REPO, env=env, stdout=log, stderr=log))
            log.close()
        yield pg, hosts, workers, folder
    finally:
        for w in workers:  # only the processes started here, by pid
            if w.poll() is None:
                w.kill()
                w.wait(10)
        pg.stop()
        for h in hosts:
            h.delete()
        shutil.rmtree(folder, ignore_errors=True)


def _worker_pid(worker_id: str | None) -> int | None:
    """The pid in a worker id ``host:pid:tag``."""
    return int(worker_id.split(":")[1]) if worker_id else None


def _children(session_factory, parent_id: int) -> list[Job]:
    with session_factory() as s:
        return list(s.scalars(select(Job).where(Job.parent_id == parent_id).order_by(Job.id)))


def _post_turbo_job(session_factory, settings, csvs: list[str]) -> int:
    from fastapi.testclient import TestClient

    from app.main import create_app

    with scope.internal(), session_factory() as s:
        key = keys.create_key(s, None, "admin", "fault test")[1]
    app = create_app(settings, session_factory)
    with TestClient(app, headers={"Authorization": f"Bearer {key}"}) as client:
        site = client.post("/v1/sites", json={"name": "rescue drill"}).json()["id"]
        ids = []
        for i, csv in enumerate(csvs):
            r = client.post("/v1/walks", data={"site_id": site}, files={"file": (f"walk{i}.csv", csv)})
            assert r.status_code == 201, r.text
            ids.append(r.json()["id"])
        body = {"kind": "turbo_feetslam", "walk_ids": ids, "params": PARAMS, "seed": SEED}
        r = client.post("/v1/jobs", json=body)
        assert r.status_code == 202, r.text
        return r.json()["id"]


def _strike(session_factory, parent_id, workers, hosts, deadline):
    """Wait until, in some round, one child has finished and two workers are each early in running
    another; then cut the first one's link and SIGKILL the second. Returns (cut, killed, round,
    child jobs of the two), indices into ``workers``."""
    pids = [w.pid for w in workers]
    while time.monotonic() < deadline:
        children = _children(session_factory, parent_id)
        for r in sorted({c.inputs["round"] for c in children}):
            this = [c for c in children if c.inputs["round"] == r]
            early = {}
            for c in this:
                pid = _worker_pid(c.worker_id)
                if c.status == "running" and c.progress < 0.5 and pid in pids:
                    early.setdefault(pids.index(pid), c.id)
            if any(c.status == "succeeded" for c in this) and len(early) >= 2:
                cut, killed = sorted(early)[:2]
                hosts[cut].link("down")
                workers[killed].send_signal(signal.SIGKILL)
                return cut, killed, r, (early[cut], early[killed])
        time.sleep(0.02)
    raise AssertionError("never saw two workers in the middle of a round")


def _direct_turbo(csvs: list[str]) -> turbo.TurboResult:
    """The same job run by one process, the engine directly, on one thread (numba's thread count
    does not change a run's result; the workers run on one each)."""
    import numba

    numba.set_num_threads(1)
    walks = [parse_walk(csv) for csv in csvs]
    return turbo.run_turbo(walks, turbo.TurboParams.from_dict({**PARAMS, "processes": 1}), SEED)


def test_turbo_job_survives_a_cut_link_and_a_killed_worker(cluster):
    pg, hosts, workers, folder = cluster
    settings = Settings(database_url=pg.url("127.0.0.1"), lease_s=LEASE_S)
    engine = engine_for(settings)
    session_factory = make_session_factory(engine)
    sim = simulate_office(N_STEPS, seed=SEED, n_walkers=N_WALKS)
    csvs = [walk_to_csv(w.walk) for w in sim.walkers]
    # the reference result, computed meanwhile in a process of its own (after the fault one worker
    # is left, and a core would idle)
    reference = concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
    direct_future = reference.submit(_direct_turbo, csvs)
    try:
        parent_id = _post_turbo_job(session_factory, settings, csvs)
        deadline = time.monotonic() + 600
        cut, killed, fault_round, (cut_job, killed_job) = _strike(
            session_factory, parent_id, workers, hosts, deadline
        )
        print(
            f"round {fault_round}: cut the link of worker {cut} (running job {cut_job}) and SIGKILLed "
            f"worker {killed} (running job {killed_job})"
        )
        while time.monotonic() < deadline:
            with session_factory() as s:
                parent = s.get(Job, parent_id)
                if parent.status not in ("queued", "running", "waiting"):
                    break
            time.sleep(0.2)
        logs = {k: (folder / f"worker-{k}.log").read_text(errors="replace") for k in range(3)}
        assert parent.status == "succeeded", (parent.status, parent.error, logs)
        assert workers[killed].wait(10) == -signal.SIGKILL
        hosts[cut].link("up")

        children = _children(session_factory, parent_id)
        with session_factory() as s:
            runs = dict(
                s.execute(
                    select(JobArtifact.job_id, func.count())
                    .where(JobArtifact.name == "run")
                    .group_by(JobArtifact.job_id)
                ).all()
            )
            roles = list(s.scalars(select(Map.role).where(Map.job_id == parent_id)))
        assert {c.status for c in children} == {"succeeded"}
        # one run per walk in round 0, final_runs_per_walk per merged walk in round 1 (the last), and
        # its runs from round-0 alignment alternatives. Round 0 leaves two walks of this seed out: walk
        # 1's best alignment is a 180 deg flip of its truth, walk 5 starts 38 m off the first map's,
        # beyond max_shift_m (20 m), so no alignment places it (issue 20 item 5)
        merged_walks = sum(bool(w["merged"]) for w in parent.result["walks"])
        assert merged_walks == N_WALKS - 2
        own = [c for c in children if c.inputs["candidate"] == 0]
        assert PARAMS["rounds"] == 1 and len(own) == N_WALKS + merged_walks * PARAMS["final_runs_per_walk"]
        assert {c.inputs["round"] for c in children if c not in own} <= {1}
        assert {c.id: runs.get(c.id, 0) for c in children} == {c.id: 1 for c in children}  # exactly once
        # the merged map, each walk's map, and round 0's merged map (kept should the job be cancelled)
        # (and the last round's own map when an earlier round is the result)
        extra = int(parent.result["result_round"] != PARAMS["rounds"])
        assert len(roles) == 1 + N_WALKS + PARAMS["rounds"] + extra and roles.count("round-0") == 1
        by_id = {c.id: c for c in children}
        survivor = workers[3 - cut - killed].pid
        for job_id in (cut_job, killed_job):  # both were taken over after their lease expired
            assert by_id[job_id].attempts == 2, by_id[job_id].message
            assert _worker_pid(by_id[job_id].worker_id) == survivor
        # the cut worker noticed its database was gone: in its job's heartbeat or, when the cut came
        # between heartbeats (a loaded machine), in its next query, which the connection refused
        assert "heartbeat of job" in logs[cut] or "accepting TCP/IP connections" in logs[cut]

        # the same job run by one process, the engine directly: the very same result
        direct = direct_future.result(timeout=max(60.0, deadline - time.monotonic()))
        with session_factory() as s:
            merged = tm.loads(s.get(Map, parent.result["maps"]["merged"]).map_file)
            per_walk = [tm.loads(s.get(Map, m).map_file) for m in parent.result["maps"]["walks"].values()]
        assert merged.equals(direct.merged_map)
        for tmap, outcome in zip(per_walk, direct.walks, strict=True):
            assert tmap.equals(outcome.map_common())
        walk_ids = parent.inputs["walk_ids"]
        assert parent.result["transforms"] == {
            str(w): o.transform.as_dict() for w, o in zip(walk_ids, direct.walks, strict=True)
        }
        assert [r["map_entropy"] for r in parent.result["rounds"]] == [
            f.map_entropy_bits for f in direct.rounds
        ]
        assert np.isfinite(parent.result["rounds"][-1]["relative_map_entropy"])
    finally:
        reference.shutdown(wait=False, cancel_futures=True)
        engine.dispose()
