"""Issue 21 under load: clients uploading walks and maps to two sites at once for a while, against a real
`feetslam serve` (uvicorn) process and separate `feetslam worker` processes, on SQLite or PostgreSQL.

    .venv/bin/python bench/site_map_load.py [--db sqlite|postgres] [--duration-s 60] [--clients 16]
        [--workers 3] [--postgres-url postgresql+psycopg://postgres@127.0.0.1:5432/feetslam_h2]

Each site is one simulated building (app/engine/sim: a "loop" building for site 1, a "rooms" building
for site 2), walked by many simulated walkers of 60-150 steps. A client works on one site (client k on
site k mod 2) and, every ``--upload-interval-s``, uploads either a walk (POST /v1/walks, then a
FootSLAM job of it with few particles: its map joins the site map when the job ends) or a finished map
(POST /v1/maps: an error-free map of a walker's true path in its own walk frame); in between it reads
the site map, its versions and its contributions. A tenth of the map uploads (``--foreign-fraction``)
are maps of the other site's building: not merged, unless one of them came first and started the map.
After ``--duration-s`` the clients stop, the queue is left to drain, and the database is checked
(directly, not through the API):

- every accepted map upload and every accepted walk's FootSLAM job is one contribution, and each
  contribution is in exactly one version (merged) or listed as not merged with its reason (lost: any
  that is not);
- each site's versions are 1..n, each made by one join that added its one contribution (version 1 is
  the founder's map itself), and each version's map equals the previous version's plus the added
  contribution's map moved by its recorded transform (replayed here with the engine);
- no response was a 5xx, and no request got an answer other than the one expected;
- what the clients read holds together: a site's current version never goes back, a page of versions
  is 1, 2, .., and a page of contributions of one status holds only that status.

Prints one JSON report per run: accepted uploads, contributions, versions, merged, not merged (by
reason), lost, 5xx, the replay's mismatches, wall time, drain time and the load average. PostgreSQL:
the database of --postgres-url is dropped and made afresh (it must be one reserved for the bench).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SITE_BUILDINGS = (("loop", 1003), ("rooms", 1001))  # (family, seed) of site 1, site 2 (tuning split)
STEP_COUNTS = (60, 90, 120, 150)
ACTIVE = ("queued", "running", "waiting")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- what the clients upload -----------------------------------------------------------------------------
@dataclass
class SiteData:
    """One building's uploads: walk CSVs (reported walks, with INS errors) and map files (error-free maps
    of true paths, each in its walker's frame)."""

    kind: str
    walks: list[bytes]
    maps: list[str]
    #: map k's frame -> the building frame (the truth of where map k belongs)
    map_truth: list = field(default_factory=list)


def make_site_data(kind: str, seed: int, walkers_per_length: int) -> SiteData:
    from app.engine import transition_map as tm
    from app.engine.sim import simulate_building_walkers
    from app.engine.transition_map import TransitionMap
    from app.engine.turbo.model import Transform
    from app.engine.walk_files import walk_to_csv

    rng = np.random.default_rng(seed)
    walks, maps, truth = [], [], []
    for n_steps in STEP_COUNTS:
        for sim in simulate_building_walkers(kind, seed, n_steps, walkers_per_length, split="tuning"):
            walks.append(walk_to_csv(sim.walk).encode())
            # the walker's true path in its walk frame (origin at its start, x along its start heading,
            # drawn uniformly), a little off that start: a finished map in a frame of its own
            t = Transform(0.0, *(float(v) for v in rng.uniform(-3, 3, 2)))
            xy = t.apply_points(sim.truth_in_walk_frame().positions_m())
            maps.append(tm.dumps(TransitionMap.from_path(xy)))
            truth.append(Transform(sim.start_pose[2], *sim.start_pose[:2]).compose(t.inverse()))
    return SiteData(kind, walks, maps, truth)


# -- processes -------------------------------------------------------------------------------------------
class Processes:
    """The server and worker processes of one run; stopped (only these, by their pid) on close."""

    def __init__(self, url: str, folder: Path, lease_s: float = 10.0, worker_nice: int = 0):
        self.url, self.folder = url, folder
        self.env = dict(
            os.environ,
            FEETSLAM_DATABASE_URL=url,
            FEETSLAM_LEASE_S=str(lease_s),
            FEETSLAM_HEARTBEAT_S="0.5",
            FEETSLAM_POLL_INTERVAL_S="0.1",
            FEETSLAM_WORKER_NICE=str(worker_nice),
        )
        self.procs: list[subprocess.Popen] = []
        self.base_url = ""
        self.key = ""

    def spawn(self, *args: str, log: str) -> subprocess.Popen:
        out = open(self.folder / log, "ab")  # noqa: SIM115 - closed with the process
        p = subprocess.Popen(
            [sys.executable, "-m", "app", *args], cwd=REPO, env=self.env, stdout=out, stderr=out
        )
        out.close()
        self.procs.append(p)
        return p

    def serve(self) -> None:
        import httpx

        from app.cli.serve import KEY_LINE_PREFIX

        port = _free_port()
        self.base_url = f"http://127.0.0.1:{port}"
        p = self.spawn("serve", "--port", str(port), "--workers", "0", log="serve.log")
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            if p.poll() is not None:
                raise RuntimeError(f"the server stopped: {self.log('serve.log')}")
            try:
                if httpx.get(f"{self.base_url}/healthz", timeout=1).status_code in (200, 503):
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        else:
            raise RuntimeError(f"the server did not come up: {self.log('serve.log')}")
        lines = [x for x in self.log("serve.log").splitlines() if x.startswith(KEY_LINE_PREFIX)]
        if not lines:
            raise RuntimeError("the server printed no admin key: is the database fresh?")
        self.key = lines[-1][len(KEY_LINE_PREFIX) :].strip()

    def workers(self, n: int) -> None:
        for k in range(n):
            self.spawn("worker", log=f"worker-{k}.log")

    def log(self, name: str) -> str:
        return (self.folder / name).read_text(errors="replace")

    def close(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)


# -- clients ---------------------------------------------------------------------------------------------
@dataclass
class Tally:
    """What the clients saw, shared by their threads (under ``lock``)."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    maps: dict[int, int] = field(default_factory=dict)  # accepted map id -> site
    walks: dict[int, int] = field(default_factory=dict)  # accepted walk id -> site
    #: accepted map id -> its frame's transform into the site's building (None: the other building's)
    map_truth: dict[int, object] = field(default_factory=dict)
    footslam_jobs: dict[int, int] = field(default_factory=dict)  # accepted FootSLAM job id -> site
    requests: Counter = field(default_factory=Counter)
    status_5xx: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    #: reads that contradict themselves or an earlier read (a version going back, gaps, wrong status)
    inconsistent: list[str] = field(default_factory=list)

    def saw(self, what: str, r, expected: tuple[int, ...]) -> bool:
        with self.lock:
            self.requests[what] += 1
            if r.status_code >= 500:
                self.status_5xx.append(f"{what}: {r.status_code} {r.text[:300]}")
            elif r.status_code not in expected:
                self.unexpected.append(f"{what}: {r.status_code} {r.text[:300]}")
        return r.status_code in expected


def _client(
    base_url: str,
    key: str,
    site_id: int,
    data: SiteData,
    foreign: SiteData,
    tally: Tally,
    stop_at: float,
    seed: int,
    upload_interval_s: float,
    walk_fraction: float,
    foreign_fraction: float,
    n_particles: int,
    walk_first: bool = False,
) -> None:
    import httpx

    rng = random.Random(seed)
    seen_version = 0
    headers = {"Authorization": f"Bearer {key}"}
    with httpx.Client(base_url=base_url, timeout=60, headers=headers) as c:
        time.sleep(rng.uniform(0, upload_interval_s))  # the clients' uploads spread over the interval
        first = True
        while time.monotonic() < stop_at:
            next_upload = time.monotonic() + upload_interval_s * rng.uniform(0.5, 1.5)
            try:
                if (first and walk_first) or rng.random() < walk_fraction:
                    csv = data.walks[rng.randrange(len(data.walks))]
                    r = c.post("/v1/walks", data={"site_id": site_id}, files={"file": ("w.csv", csv)})
                    if tally.saw("upload_walk", r, (201,)):
                        walk_id = r.json()["id"]
                        with tally.lock:
                            tally.walks[walk_id] = site_id
                        body = {
                            "kind": "footslam",
                            "walk_id": walk_id,
                            "params": {"n_particles": n_particles},
                            "seed": rng.randrange(1 << 30),
                        }
                        r = c.post("/v1/jobs", json=body)
                        if tally.saw("post_footslam", r, (202,)):
                            with tally.lock:
                                tally.footslam_jobs[r.json()["id"]] = site_id
                else:
                    own = rng.random() >= foreign_fraction
                    pool = data if own else foreign
                    k = rng.randrange(len(pool.maps))
                    body = pool.maps[k]
                    r = c.post(
                        "/v1/maps",
                        params={"site_id": site_id},
                        content=body,
                        headers={"content-type": "application/json"},
                    )
                    if tally.saw("upload_map", r, (201,)):
                        with tally.lock:
                            tally.maps[r.json()["id"]] = site_id
                            tally.map_truth[r.json()["id"]] = pool.map_truth[k] if own else None
                while time.monotonic() < min(next_upload, stop_at):
                    what = rng.choice(("map", "versions", "contributions"))
                    if what == "map":
                        r = c.get(f"/v1/sites/{site_id}/map")
                        if tally.saw("get_site_map", r, (200, 404)) and r.status_code == 200:
                            now = r.json()["version"]
                            if now < seen_version:  # a reader never sees the site map go back
                                tally.inconsistent.append(f"version {now} after {seen_version}")
                            seen_version = max(seen_version, now)
                    elif what == "versions":
                        r = c.get(f"/v1/sites/{site_id}/map/versions", params={"limit": 20})
                        if tally.saw("get_versions", r, (200,)):
                            numbers = [v["version"] for v in r.json()["items"]]
                            if numbers != list(range(1, len(numbers) + 1)):
                                tally.inconsistent.append(f"versions {numbers}")
                    else:
                        status = rng.choice(("merged", "not_merged", "pending", "failed"))
                        r = c.get(
                            f"/v1/sites/{site_id}/map/contributions", params={"status": status, "limit": 20}
                        )
                        if tally.saw("get_contributions", r, (200,)):
                            other = [x["id"] for x in r.json()["items"] if x["status"] != status]
                            if other or r.json()["total"] < len(r.json()["items"]):
                                tally.inconsistent.append(f"?status={status}: {other}, {r.json()['total']}")
                    time.sleep(rng.uniform(0.05, 0.3))
            except httpx.HTTPError as exc:
                with tally.lock:
                    tally.unexpected.append(f"connection: {type(exc).__name__}: {exc}")
            first = False
            time.sleep(max(0.0, min(next_upload, stop_at) - time.monotonic()))


# -- the checks ------------------------------------------------------------------------------------------
def _drain(url: str, timeout_s: float) -> tuple[float, int]:
    """Wait until no job is queued, running or waiting; (seconds waited, jobs still active)."""
    from sqlalchemy import func, select

    from app.db.models import Job
    from app.db.session import make_engine

    engine = make_engine(url)
    t0 = time.monotonic()
    try:
        while True:
            with engine.connect() as conn:
                n = int(conn.scalar(select(func.count()).select_from(Job).where(Job.status.in_(ACTIVE))) or 0)
            if n == 0 or time.monotonic() - t0 > timeout_s:
                return time.monotonic() - t0, n
            time.sleep(0.5)
    finally:
        engine.dispose()


def check(url: str, tally: Tally, site_ids: list[int]) -> dict:
    """Every accepted upload in exactly one version or not merged with a reason; versions 1..n, one
    contribution added each, each version's map the previous one plus the added map as recorded."""
    from sqlalchemy import select

    from app.db.models import Job, Map, SiteMapContribution, SiteMapVersion
    from app.db.session import make_engine
    from app.engine import transition_map as tm
    from app.engine.turbo.model import Transform

    engine = make_engine(url)
    problems: list[str] = []
    try:
        with engine.connect() as conn:
            rows = conn.execute(select(SiteMapContribution)).mappings().all()
            versions = conn.execute(select(SiteMapVersion)).mappings().all()
            jobs = {j["id"]: j for j in conn.execute(select(Job)).mappings().all()}
            by_map: dict[int, list] = {}
            by_source: dict[int, list] = {}
            for c in rows:
                if c["kind"] == "map" and c["map_id"] is not None:
                    by_map.setdefault(c["map_id"], []).append(c)
                if c["source_job_id"] is not None:
                    by_source.setdefault(c["source_job_id"], []).append(c)
            footslam_failed = [j for j in tally.footslam_jobs if jobs[j]["status"] != "succeeded"]
            for j in footslam_failed:
                problems.append(f"FootSLAM job {j} {jobs[j]['status']}: {jobs[j]['error']}")
            accepted = [(f"map {m}", by_map.get(m, [])) for m in tally.maps]
            accepted += [(f"FootSLAM job {j}", by_source.get(j, [])) for j in tally.footslam_jobs]
            lost = []
            for what, found in accepted:
                if len(found) != 1:
                    lost.append(what)
                    problems.append(f"{what}: {len(found)} contributions")
                    continue
                (c,) = found
                if c["status"] == "merged" and c["version"] is not None:
                    continue
                if c["status"] == "not_merged" and c["reason"]:
                    continue
                lost.append(what)
                problems.append(f"{what}: contribution {c['id']} {c['status']} (reason {c['reason']!r})")
            extra = len(rows) - len(accepted)
            if extra:
                problems.append(f"{extra} contributions that no client's accepted upload made")
            replay_mismatches = 0
            per_site = {}
            for s in site_ids:
                vs = sorted((v for v in versions if v["site_id"] == s), key=lambda v: v["version"])
                cs = [c for c in rows if c["site_id"] == s]
                numbers = [v["version"] for v in vs]
                if numbers != list(range(1, len(vs) + 1)):
                    problems.append(f"site {s}: versions {numbers} are not 1..{len(vs)}")
                merged = [c for c in cs if c["status"] == "merged"]
                at: dict[int, list] = {}
                for c in merged:
                    at.setdefault(c["version"], []).append(c)
                previous = None
                hexes = 0
                for v in vs:
                    added = at.get(v["version"], [])
                    if len(added) != 1:
                        problems.append(f"site {s} version {v['version']}: {len(added)} contributions added")
                        previous = None
                        continue
                    (c,) = added
                    job = jobs.get(v["job_id"])
                    if job is None or job["inputs"].get("contribution_id") != c["id"]:
                        problems.append(
                            f"site {s} version {v['version']}: made by job {v['job_id']}, not c's"
                        )
                    own = tm.loads(conn.scalar(select(Map.map_file).where(Map.id == c["map_id"])))
                    stored = tm.loads(conn.scalar(select(Map.map_file).where(Map.id == v["map_id"])))
                    if previous is None:
                        expected = own if v["version"] == 1 else None
                        if v["version"] == 1 and (v["map_id"] != c["map_id"] or c["rotation_rad"] != 0.0):
                            problems.append(f"site {s} version 1 is not its founder's map")
                    else:
                        located = ((job or {}).get("result") or {}).get("localized") or {}
                        if located.get("map_id") is not None:  # a walk localised before it joined
                            own = tm.loads(
                                conn.scalar(select(Map.map_file).where(Map.id == located["map_id"]))
                            )
                            expected = tm.sum_maps([previous, own])
                        else:
                            t = Transform(c["rotation_rad"], c["tx_m"], c["ty_m"])
                            expected = tm.sum_maps([previous, t.apply_map(own)])
                    if expected is None or not stored.equals(expected):
                        replay_mismatches += 1
                        problems.append(f"site {s} version {v['version']}: its map is not the replayed merge")
                    previous = stored
                    hexes = int(stored.n_hexes)
                placed = _placement(conn, merged, tally.map_truth)
                reasons = Counter(
                    (c["reason"] or "").split(":")[0] for c in cs if c["status"] == "not_merged"
                )
                joins = [j for j in jobs.values() if j["kind"] == "site_map_join" and j["site_id"] == s]
                took = [
                    (j["finished_at"] - j["started_at"]).total_seconds()
                    for j in joins
                    if j["finished_at"] is not None and j["started_at"] is not None
                ]
                per_site[str(s)] = {
                    "contributions": len(cs),
                    "versions": len(vs),
                    "merged": len(merged),
                    "not_merged": sum(reasons.values()),
                    "not_merged_reasons": dict(reasons),
                    "hexes": hexes,
                    "join_jobs": len(joins),
                    "joins_retried": sum(1 for j in joins if j["attempts"] > 1 or j["last_error"]),
                    "join_s_mean": round(float(np.mean(took)), 2) if took else None,
                    "join_s_max": round(float(np.max(took)), 2) if took else None,
                    **placed,
                }
    finally:
        engine.dispose()
    return {
        "lost": len(lost),
        "footslam_failed": len(footslam_failed),
        "replay_mismatches": replay_mismatches,
        "sites": per_site,
        "problems": problems[:20],
        "n_problems": len(problems),
    }


def _placement(conn, merged: list, truth: dict) -> dict:
    """How well the merged map contributions are placed: each one's recorded transform relative to the
    first merged map of the site's own building, against the truth (error deg, mean error m over the
    map's hexagons); and how many maps of the other building were merged (each one misplaced)."""
    from sqlalchemy import select

    from app.db.models import Map
    from app.engine import transition_map as tm
    from app.engine.hexgrid import hex_to_point
    from app.engine.turbo.model import Transform, wrap_rad

    own = sorted(
        (c for c in merged if c["kind"] == "map" and truth.get(c["map_id"]) is not None),
        key=lambda c: c["version"],
    )
    maps = [c for c in merged if c["kind"] == "map" and c["map_id"] in truth]
    foreign = sum(1 for c in maps if truth[c["map_id"]] is None)
    out: dict = {"foreign_maps_merged": foreign, "own_maps_merged": len(own)}
    if len(own) < 2:
        return out
    ref = own[0]
    r_ref = Transform(ref["rotation_rad"], ref["tx_m"], ref["ty_m"])
    rot_err, pos_err = [], []
    for c in own[1:]:
        found = r_ref.inverse().compose(Transform(c["rotation_rad"], c["tx_m"], c["ty_m"]))
        true = truth[ref["map_id"]].inverse().compose(truth[c["map_id"]])
        tmap = tm.loads(conn.scalar(select(Map.map_file).where(Map.id == c["map_id"])))
        x, y = hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1], tmap.hex_radius_m)
        pts = np.stack([x, y], 1)
        d = found.apply_points(pts) - true.apply_points(pts)
        rot_err.append(abs(math.degrees(float(wrap_rad(found.rotation_rad - true.rotation_rad)))))
        pos_err.append(float(np.hypot(d[:, 0], d[:, 1]).mean()))
    ok = sum(1 for a, b in zip(rot_err, pos_err, strict=True) if a < 3.0 and b < 1.0)
    out |= {
        "own_maps_within_1m_3deg_of_the_first": f"{ok}/{len(rot_err)}",
        "own_maps_rotation_error_deg_median": round(float(np.median(rot_err)), 2),
        "own_maps_position_error_m_median": round(float(np.median(pos_err)), 2),
        "own_maps_turned_over_90deg": sum(1 for a in rot_err if a > 90.0),
    }
    return out


# -- one run ---------------------------------------------------------------------------------------------
def run(
    url: str,
    duration_s: float = 60.0,
    clients: int = 16,
    workers: int = 3,
    upload_interval_s: float = 8.0,
    walk_fraction: float = 0.3,
    foreign_fraction: float = 0.1,
    n_particles: int = 50,
    worker_nice: int = 0,
    walkers_per_length: int = 6,
    drain_timeout_s: float = 900.0,
    seed: int = 2026,
) -> dict:
    """One run against a fresh, empty database ``url``: a server and ``workers`` worker processes."""
    import httpx

    t_start = time.monotonic()
    data = [make_site_data(kind, s, walkers_per_length) for kind, s in SITE_BUILDINGS]
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        procs = Processes(url, Path(tmp), worker_nice=worker_nice)
        try:
            procs.serve()
            procs.workers(workers)
            with httpx.Client(
                base_url=procs.base_url, timeout=30, headers={"Authorization": f"Bearer {procs.key}"}
            ) as admin:
                sites, keys = [], []
                for k, (kind, _) in enumerate(SITE_BUILDINGS):
                    site = admin.post("/v1/sites", json={"name": f"site {k + 1} ({kind})"}).json()["id"]
                    sites.append(site)
                    body = {"site_id": site, "role": "contributor"}
                    keys.append(admin.post("/v1/keys", json=body).json()["key"])
            tally = Tally()
            t0 = time.monotonic()
            setup_s = t0 - t_start
            stop_at = t0 + duration_s
            threads = [
                threading.Thread(
                    target=_client,
                    args=(procs.base_url, keys[k % 2], sites[k % 2], data[k % 2], data[1 - k % 2]),
                    kwargs={
                        "tally": tally,
                        "stop_at": stop_at,
                        "seed": seed + k,
                        "upload_interval_s": upload_interval_s,
                        "walk_fraction": walk_fraction,
                        "foreign_fraction": foreign_fraction,
                        "n_particles": n_particles,
                        "walk_first": k == 0,  # so that a short run has a walk too
                    },
                    daemon=True,
                )
                for k in range(clients)
            ]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            wall_s = time.monotonic() - t0
            load_during = os.getloadavg()
            drain_s, still_active = _drain(url, drain_timeout_s)
            logs_5xx = "Traceback" in procs.log("serve.log")
            worker_tracebacks = sum(procs.log(f"worker-{k}.log").count("Traceback") for k in range(workers))
            t_stop = time.monotonic()
        finally:
            procs.close()
    stop_s = time.monotonic() - t_stop
    t_check = time.monotonic()
    report = check(url, tally, sites)
    check_s = time.monotonic() - t_check
    return {
        "database": url.split(":", 1)[0].split("+")[0],
        "clients": clients,
        "workers": workers,
        "worker_nice": worker_nice,
        "upload_interval_s": upload_interval_s,
        "duration_s": duration_s,
        "wall_s": round(wall_s, 1),
        "drain_s": round(drain_s, 1),
        "setup_s": round(setup_s, 1),  # the uploads simulated, the server and workers started
        "stop_s": round(stop_s, 1),
        "check_s": round(check_s, 1),
        "jobs_still_active": still_active,
        "requests": sum(tally.requests.values()),
        "by_request": dict(tally.requests),
        "accepted_walks": len(tally.walks),
        "accepted_footslam_jobs": len(tally.footslam_jobs),
        "accepted_maps": len(tally.maps),
        "accepted_contributions": len(tally.maps) + len(tally.footslam_jobs),
        "status_5xx": len(tally.status_5xx),
        "first_5xx": tally.status_5xx[:3],
        "unexpected": len(tally.unexpected),
        "inconsistent_reads": len(tally.inconsistent),
        "first_inconsistent": tally.inconsistent[:3],
        "first_unexpected": tally.unexpected[:3],
        "server_traceback": logs_5xx,
        "worker_tracebacks": worker_tracebacks,
        "versions": sum(s["versions"] for s in report["sites"].values()),
        "merged": sum(s["merged"] for s in report["sites"].values()),
        "not_merged": sum(s["not_merged"] for s in report["sites"].values()),
        **report,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_end_of_load": [round(x, 2) for x in load_during],
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
    }


def fresh_postgres(url: str) -> None:
    """Drop and make afresh the database of ``url`` (reserved for the bench), then nothing else."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    u = make_url(url)
    admin = create_engine(u.set(database="postgres"), isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{u.database}" WITH (FORCE)'))
            conn.execute(text(f'CREATE DATABASE "{u.database}"'))
    finally:
        admin.dispose()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", choices=("sqlite", "postgres"), default="sqlite")
    ap.add_argument("--duration-s", type=float, default=60.0)
    ap.add_argument("--clients", type=int, default=16)
    ap.add_argument("--workers", type=int, default=3)
    ap.add_argument("--upload-interval-s", type=float, default=8.0, help="per client, mean")
    ap.add_argument("--walk-fraction", type=float, default=0.3)
    ap.add_argument("--foreign-fraction", type=float, default=0.1, help="map uploads of the other building")
    ap.add_argument("--n-particles", type=int, default=50)
    ap.add_argument(
        "--worker-nice",
        type=int,
        default=0,
        help="the workers' niceness (the service's default is 10: on a machine shared with other work at "
        "niceness 0 the joins then get only the CPU it leaves)",
    )
    ap.add_argument("--drain-timeout-s", type=float, default=900.0)
    ap.add_argument("--postgres-url", default="postgresql+psycopg://postgres@127.0.0.1:5432/feetslam_h2")
    args = ap.parse_args()
    kwargs = {
        "duration_s": args.duration_s,
        "clients": args.clients,
        "workers": args.workers,
        "upload_interval_s": args.upload_interval_s,
        "walk_fraction": args.walk_fraction,
        "foreign_fraction": args.foreign_fraction,
        "n_particles": args.n_particles,
        "worker_nice": args.worker_nice,
        "drain_timeout_s": args.drain_timeout_s,
    }
    if args.db == "postgres":
        fresh_postgres(args.postgres_url)
        report = run(args.postgres_url, **kwargs)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            report = run(f"sqlite:///{tmp}/site_map_load.db", **kwargs)
    print(json.dumps(report, indent=2))
    ok = report["lost"] == 0 and report["status_5xx"] == 0 and report["n_problems"] == 0
    ok = ok and report["unexpected"] == 0 and report["inconsistent_reads"] == 0
    return 0 if ok and report["jobs_still_active"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
