"""Issue 21's must-show on simulated buildings (app/engine/sim), through the API and a real worker:

- four finished maps of one building, uploaded as maps only (each in a random rigid frame of its own),
  are all merged into the site map's current version, and the transforms the joins recorded put any
  map relative to any other within 1 m and 3 deg of the truth (relative, because the site frame is a
  gauge: the first map's);
- a walk of another building, run through FootSLAM on the site, is listed as not merged with its
  reason and the site map does not change (no new version, the same map, bit for bit).

Measured (hall, seed 1006, 600 steps per walker, maps in frames turned and shifted by up to 20 m):
worst relative error 0.62 deg and 0.26 m (mean over the moved map's hexagons), joined one by one or
merged by one merge_maps job. Map-only alignment is
not reliable on every building: on near-symmetric ones (a single-ring loop, two parallel corridors)
the join puts a map turned by 180 deg, and on some hall and wings seeds the shared-area test leaves
maps of the same building out (bench/RESULTS.md, "Issue 21: site map under load")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine import transition_map as tm
from app.engine.hexgrid import hex_to_point
from app.engine.sim import simulate_building, simulate_building_walkers
from app.engine.transition_map import TransitionMap
from app.engine.turbo.model import Transform, wrap_rad
from app.engine.walk_files import walk_to_csv

BUILDING = ("hall", 1006, 600)  # family, seed, steps per walker
FOREIGN = ("loop", 1003, 300)


def _upload(client, tmap: TransitionMap, site_id: int) -> int:
    r = client.post(
        "/v1/maps",
        params={"site_id": site_id},
        content=tm.dumps(tmap),
        headers={"content-type": "application/json"},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _run_all(worker) -> list[int]:
    done = []
    while (job_id := worker.run_once()) is not None:
        done.append(job_id)
    return done


def relative_errors(found: Transform, true: Transform, tmap: TransitionMap) -> tuple[float, float]:
    """(rotation error deg, mean position error m over ``tmap``'s hexagon centres) of a transform."""
    x, y = hex_to_point(tmap.qr[:, 0], tmap.qr[:, 1], tmap.hex_radius_m)
    pts = np.stack([x, y], 1)
    d = found.apply_points(pts) - true.apply_points(pts)
    rot = abs(math.degrees(float(wrap_rad(found.rotation_rad - true.rotation_rad))))
    return rot, float(np.hypot(d[:, 0], d[:, 1]).mean())


@pytest.fixture(scope="module")
def building_maps() -> tuple[list[TransitionMap], list[Transform]]:
    """Four error-free maps of one building's walkers, map k in frame T_k (building -> map k)."""
    kind, seed, n_steps = BUILDING
    sims = simulate_building_walkers(kind, seed, n_steps, 4)
    rng = np.random.default_rng(7)
    frames = [
        Transform(float(rng.uniform(-math.pi, math.pi)), *(float(v) for v in rng.uniform(-20, 20, 2)))
        for _ in sims
    ]
    paths = [t.apply_points(s.truth.positions_m()) for t, s in zip(frames, sims, strict=True)]
    maps = [TransitionMap.from_path(xy) for xy in paths]
    return maps, frames


def _worst_relative(recorded: list[Transform], frames: list[Transform], maps) -> tuple[float, float]:
    """The worst (deg, m) over ordered pairs of map i's placement relative to map j, against the truth."""
    worst_rot, worst_pos = 0.0, 0.0
    for i in range(len(maps)):
        for j in range(len(maps)):
            if i == j:
                continue
            found = recorded[j].inverse().compose(recorded[i])  # map i -> map j, as the site has them
            true = frames[j].compose(frames[i].inverse())
            rot, pos = relative_errors(found, true, maps[i])
            worst_rot, worst_pos = max(worst_rot, rot), max(worst_pos, pos)
    return worst_rot, worst_pos


def _site_with_maps(client, worker, maps: list[TransitionMap]) -> tuple[int, list[int]]:
    site = client.post("/v1/sites", json={"name": "hall"}).json()["id"]
    ids = [_upload(client, m, site) for m in maps]
    assert len(_run_all(worker)) == len(maps)  # one join each, one at a time in order
    return site, ids


def test_four_maps_of_one_building_merge_within_1_m_and_3_deg_of_the_truth(client, worker, building_maps):
    maps, frames = building_maps
    site, ids = _site_with_maps(client, worker, maps)
    current = client.get(f"/v1/sites/{site}/map").json()
    assert current["version"] == 4
    by_map = {c["map_id"]: c for c in current["contributions"]}
    assert sorted(by_map) == sorted(ids) and all(c["status"] == "merged" for c in by_map.values())
    recorded = [Transform(**by_map[m]["transform"]) for m in ids]  # map k -> site frame
    assert recorded[0] == Transform()  # the first map's frame is the site frame
    worst_rot, worst_pos = _worst_relative(recorded, frames, maps)
    print(f"worst relative transform error {worst_rot:.2f} deg, {worst_pos:.2f} m")  # shown with -s
    assert worst_rot < 3.0 and worst_pos < 1.0, (worst_rot, worst_pos)
    # the version's map is the four maps, each moved once by its recorded transform, summed
    moved = tm.sum_maps([maps[0]] + [t.apply_map(m) for t, m in zip(recorded[1:], maps[1:], strict=True)])
    assert tm.loads(client.get(f"/v1/maps/{current['map_id']}/file").content).equals(moved)


def test_four_maps_merged_by_one_merge_maps_job_make_version_1_within_1_m_and_3_deg(
    client, worker, building_maps
):
    """The four maps held on a manual site, merged by one merge_maps job the FeetSLAM way (lowest map
    entropy first, each aligned to the merge so far, eq. 35/37): version 1 holds all four, placed
    relative to each other within 1 m and 3 deg (one map was 8.4 m off, a lane, when a map was
    aligned on the lattice shifts alone: MergeParams.map_sub_cells)."""
    maps, frames = building_maps
    site = client.post("/v1/sites", json={"name": "hall", "map_joining": "manual"}).json()["id"]
    ids = [_upload(client, m, site) for m in maps]
    assert _run_all(worker) == []  # manual: held
    r = client.post("/v1/jobs", json={"kind": "merge_maps", "map_ids": ids})
    assert r.status_code == 202, r.text
    worker.run_once()
    job = client.get(f"/v1/jobs/{r.json()['id']}").json()
    assert job["status"] == "succeeded", job
    current = client.get(f"/v1/sites/{site}/map").json()
    assert current["version"] == 1
    by_map = {c["map_id"]: c for c in current["contributions"]}
    assert sorted(by_map) == sorted(ids) and all(c["status"] == "merged" for c in by_map.values())
    recorded = [Transform(**by_map[m]["transform"]) for m in ids]
    worst_rot, worst_pos = _worst_relative(recorded, frames, maps)
    print(f"one merge_maps job: worst relative transform error {worst_rot:.2f} deg, {worst_pos:.2f} m")
    assert worst_rot < 3.0 and worst_pos < 1.0, (worst_rot, worst_pos)
    moved = tm.sum_maps([t.apply_map(m) for t, m in zip(recorded, maps, strict=True)])
    assert tm.loads(client.get(f"/v1/maps/{current['map_id']}/file").content).equals(moved)


def test_a_walk_of_another_building_is_not_merged_and_the_site_map_does_not_change(
    client, worker, building_maps
):
    maps, _ = building_maps
    site, _ = _site_with_maps(client, worker, maps[:2])
    before = client.get(f"/v1/sites/{site}/map").json()
    before_file = client.get(f"/v1/maps/{before['map_id']}/file").content
    kind, seed, n_steps = FOREIGN
    walk = simulate_building(kind, seed, n_steps).walk
    r = client.post("/v1/walks", data={"site_id": site}, files={"file": ("w.csv", walk_to_csv(walk))})
    assert r.status_code == 201, r.text
    job = client.post(
        "/v1/jobs",
        json={"kind": "footslam", "walk_id": r.json()["id"], "params": {"n_particles": 100}, "seed": 4},
    ).json()
    assert len(_run_all(worker)) == 2  # the FootSLAM job, then its map's join
    fs = client.get(f"/v1/jobs/{job['id']}").json()
    assert fs["status"] == "succeeded", fs
    (left,) = client.get(f"/v1/sites/{site}/map/contributions", params={"status": "not_merged"}).json()[
        "items"
    ]
    assert left["kind"] == "walk" and left["source_job_id"] == job["id"]
    assert left["map_id"] == fs["result"]["maps"]["accumulated"]
    assert left["reason"].startswith("shares no area") and left["version"] == 2 and left["transform"] is None
    after = client.get(f"/v1/sites/{site}/map").json()
    assert (after["version"], after["map_id"], after["hexes"]) == (2, before["map_id"], before["hexes"])
    assert client.get(f"/v1/maps/{after['map_id']}/file").content == before_file
    versions = client.get(f"/v1/sites/{site}/map/versions").json()
    assert versions["total"] == 2
    assert versions["items"][-1]["not_merged"] == [{"contribution_id": left["id"], "reason": left["reason"]}]
