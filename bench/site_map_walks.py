"""Issue 21's must-show: walks of one building uploaded one by one over HTTP to a real `feetslam serve`
(SQLite, its embedded worker), each run by FootSLAM and joined to the site map automatically.

    .venv/bin/python bench/site_map_walks.py [--seed 7] [--walks 8] [--steps 600] [--particles 2000]

Per walk: the version it made, the version's map entropy (eq. 26), the wall time of its FootSLAM job
and of its join job (the join's localising run is one FootSLAM run of the walk: the issue's "at most 2
FootSLAM runs" is the join time over the FootSLAM job's). Then every walk's path in the site frame
(the first walk's FootSLAM path, the others' join paths) fitted to the truth by **one** rigid transform
(app/engine/rigid_fit.py): the mean distance left per walk. Then a rebuild over the same walks
(POST /v1/sites/{id}/map/rebuild): the relative map entropy (eq. 35/37) between the final version and
the rebuild both ways, and the rebuild's paths (each walk's own FootSLAM path moved by its rebuilt
transform) fitted the same way. Walks come from simulate_office (seed = the building's).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from app.cli.serve import KEY_LINE_PREFIX
from app.engine.rigid_fit import fit_paths
from app.engine.sim import simulate_office
from app.engine.turbo.model import Transform
from app.engine.walk_files import walk_to_csv

REPO = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(client: httpx.Client, job_id: int, timeout_s: float = 3600) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            return job
        if time.monotonic() > deadline:
            raise TimeoutError(job)
        time.sleep(0.2)


def _seconds(job: dict) -> float:
    parse = np.datetime64
    return float(
        (parse(job["finished_at"].rstrip("Z")) - parse(job["started_at"].rstrip("Z")))
        / np.timedelta64(1, "s")
    )


def _xy(path: dict) -> np.ndarray:
    return np.stack([np.asarray(path["x_m"]), np.asarray(path["y_m"])], 1)


def _fit(paths: list[np.ndarray], truths: list[np.ndarray]) -> tuple[list[float], float]:
    """Each walk's mean distance to its truth after one rigid fit of all paths; the fit's rotation, deg."""
    fit, errors = fit_paths(paths, truths)
    return errors, math.degrees(fit.rotation_rad)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--walks", type=int, default=8)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--particles", type=int, default=2000)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    sim = simulate_office(args.steps, args.seed, n_walkers=args.walks)
    truths = [w.truth.positions_m() for w in sim.walkers]
    with tempfile.TemporaryDirectory() as tmp:
        port = _free_port()
        env = dict(os.environ, FEETSLAM_DATABASE_URL=f"sqlite:///{tmp}/bench.db")
        log = Path(tmp) / "serve.log"
        with open(log, "wb") as out:
            server = subprocess.Popen(
                [sys.executable, "-m", "app", "serve", "--port", str(port), "--workers", "1"],
                cwd=REPO,
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        try:
            base = f"http://127.0.0.1:{port}"
            for _ in range(600):
                try:
                    if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.1)
            key_line = next(x for x in log.read_text().splitlines() if x.startswith(KEY_LINE_PREFIX))
            key = key_line[len(KEY_LINE_PREFIX) :].strip()
            client = httpx.Client(base_url=base, headers={"Authorization": f"Bearer {key}"}, timeout=60)
            site = client.post("/v1/sites", json={"name": f"office {args.seed}"}).json()["id"]
            rows, paths, own_paths = [], [], []
            for i, w in enumerate(sim.walkers):
                r = client.post(
                    "/v1/walks", data={"site_id": site}, files={"file": (f"w{i}.csv", walk_to_csv(w.walk))}
                )
                r.raise_for_status()
                params = {"n_particles": args.particles}
                job = client.post(
                    "/v1/jobs",
                    json={"kind": "footslam", "walk_id": r.json()["id"], "params": params, "seed": i},
                ).json()
                fs = _wait(client, job["id"])
                assert fs["status"] == "succeeded", fs
                own = client.get(f"/v1/jobs/{job['id']}/path").json()
                own_paths.append(np.stack([own["x_m"], own["y_m"], own["heading_rad"]], 1))
                contribs = client.get(f"/v1/sites/{site}/map/contributions").json()["items"]
                c = next(c for c in contribs if c["source_job_id"] == job["id"])
                join = _wait(client, c["join_job_id"])
                c = next(
                    x
                    for x in client.get(f"/v1/sites/{site}/map/contributions").json()["items"]
                    if x["id"] == c["id"]
                )
                site_map = client.get(f"/v1/sites/{site}/map").json()
                located = (join.get("result") or {}).get("localized")
                paths.append(_xy(client.get(f"/v1/jobs/{join['id']}/path").json()) if located else _xy(own))
                rows.append(
                    {
                        "walk": i,
                        "status": c["status"],
                        "reason": c["reason"],
                        "version": site_map["version"],
                        "map_entropy_bits": site_map["map_entropy_bits"],
                        "footslam_s": _seconds(fs),
                        "join_s": _seconds(join),
                        "localized": located is not None,
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
            merged = [k for k, r in enumerate(rows) if r["status"] == "merged"]
            per_walk, rot_deg = _fit([paths[k] for k in merged], [truths[k] for k in merged])
            final = client.get(f"/v1/sites/{site}/map").json()
            rebuild = client.post(f"/v1/sites/{site}/map/rebuild", json={}).json()
            rb = _wait(client, rebuild["id"])
            assert rb["status"] == "succeeded", rb
            rebuilt_id = rb["result"]["maps"]["merged"]
            d_fr = client.get(f"/v1/maps/{final['map_id']}/compare/{rebuilt_id}").json()
            d_rf = client.get(f"/v1/maps/{rebuilt_id}/compare/{final['map_id']}").json()
            by_contribution = {x["contribution_id"]: x for x in rb["result"]["contributions"]}
            contribs = client.get(f"/v1/sites/{site}/map/contributions").json()["items"]
            rb_paths, rb_truths = [], []
            for k, c in enumerate(contribs):
                t = by_contribution.get(c["id"], {}).get("transform")
                if t is not None:
                    rb_paths.append(Transform(**t).apply_points(own_paths[k][:, :2]))
                    rb_truths.append(truths[k])
            rb_per_walk, rb_rot = _fit(rb_paths, rb_truths) if rb_paths else ([], float("nan"))
            rebuilt = client.get(f"/v1/maps/{rebuilt_id}/entropy").json()
            summary = {
                "seed": args.seed,
                "walks": args.walks,
                "steps": args.steps,
                "particles": args.particles,
                "rows": rows,
                "merged": len(merged),
                "path_error_m": per_walk,
                "path_error_mean_m": float(np.mean(per_walk)),
                "fit_rotation_deg": rot_deg,
                "final_map_entropy_bits": final["map_entropy_bits"],
                "rebuild_map_entropy_bits": rebuilt["map_entropy"],
                "relative_final_to_rebuild_bits": d_fr["relative_map_entropy"],
                "relative_rebuild_to_final_bits": d_rf["relative_map_entropy"],
                "rebuild_path_error_m": rb_per_walk,
                "rebuild_path_error_mean_m": float(np.mean(rb_per_walk)) if rb_per_walk else None,
                "join_over_footslam": [r["join_s"] / r["footslam_s"] for r in rows],
            }
            print(json.dumps({k: v for k, v in summary.items() if k != "rows"}, indent=1))
            if args.json:
                Path(args.json).write_text(json.dumps(summary, indent=1))
        finally:
            server.terminate()
            server.wait(30)


if __name__ == "__main__":
    main()
