"""Candidate "shares no area" criteria for Turbo FeetSLAM's round 0 (issue 20 item 5), on the walks of
turbo_foreign.py: office walks against the walks merged before them, foreign walks against all four.

    .venv/bin/python bench/turbo_criteria.py [--seeds 1,2,3] [--steps 500] [--particles 300] [--cache DIR]

Per alignment (the best of :func:`app.engine.alignment.align_path`, as round 0 finds it) it prints:
``crit``, today's criterion (:func:`app.engine.turbo.rounds.shared_area`); the score split into the
hexagons both maps hold, the walk's only and the merge's only (KL of eq. 35/37 per part, bits);
``gain``, the moved path's crossings' mean log2(6 p) under the merge's eq. 18 probabilities;
``walk_kl``, the mean Dirichlet KL over the walk's own hexagons only; ``z``, the best rotation's
score below the profile's median in robust standard deviations; and ``evidence``, the gain in
FootSLAM's log evidence per step when the walk is run from that alignment with the merge as prior
(the Turbo start spread) over its own run. Round-0 runs are cached in ``--cache`` (npz per walk).
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import replace

import numpy as np

from app.engine import alignment
from app.engine import entropy as ent
from app.engine import transition_map as tm
from app.engine.footslam import FootSlamParams, run_footslam
from app.engine.sim import simulate_building, simulate_office
from app.engine.transition_map import TransitionMap
from app.engine.turbo import Transform, TurboParams, rounds

FAMILIES = ("loop", "hall", "wings", "rooms")
BITS_PER_NAT = 1.0 / math.log(2.0)


def own_run(cache: str, key: str, walk, fs: FootSlamParams, seed: int):
    """(best path, accumulated map, log evidence nats) of a walk's round-0 run, cached."""
    f = os.path.join(cache, key + ".npz")
    if os.path.exists(f):
        d = np.load(f)
        return d["path"], TransitionMap(d["qr"], d["counts"]), float(d["ev"])
    r = run_footslam(walk, fs, seed)
    m = r.accumulated_map
    np.savez(f, path=r.best_path, qr=m.qr, counts=m.counts, ev=r.log_evidence_nats)
    return r.best_path, m, r.log_evidence_nats


def figures(path: np.ndarray, merged: TransitionMap, al: alignment.PathAlignment) -> dict:
    t = Transform(al.rotation_rad, al.tx_m, al.ty_m)
    w = TransitionMap.from_path(t.apply_points(path), merged.hex_radius_m, merged.alpha)
    keys, u, v = ent.union_params(w, merged)
    in_w, in_m = np.isin(keys, w.keys), np.isin(keys, merged.keys)
    kl = ent.dirichlet_kl_nats(u, v) * BITS_PER_NAT
    rows = merged.lookup(w.qr)
    pm = merged.u()[rows[rows >= 0]]
    crossings = w.counts[rows >= 0]
    gain = float((crossings * np.log2(6 * pm / pm.sum(1, keepdims=True))).sum() / max(crossings.sum(), 1))
    vw = np.full_like(w.counts, merged.alpha)
    vw[rows >= 0] = pm
    cs = np.asarray(al.coarse_scores, np.float64)
    cs = cs[np.isfinite(cs)]
    med = float(np.median(cs))
    return {
        "shared_kl": float(kl[in_w & in_m].sum()),
        "walk_only_kl": float(kl[in_w & ~in_m].sum()),
        "merge_only_kl": float(kl[~in_w & in_m].sum()),
        "merge_only_hexes": int((~in_w & in_m).sum()),
        "gain": gain,
        "walk_kl": float((ent.dirichlet_kl_nats(w.u(), vw) * BITS_PER_NAT).mean()),
        "z": (med - al.score) / (1.4826 * float(np.median(np.abs(cs - med)))),
        "transform": t,
    }


def report(label: str, walk, run, merged: TransitionMap, k: int, params: TurboParams, seed: int) -> Transform:
    """Print every criterion of one walk's best alignment to the ``k`` walks merged so far."""
    path = run[0][:, :2]
    shift = min(500.0, rounds._extent_m(path) + rounds._map_extent_m(merged) + 2.0)
    al = alignment.align_path(path, merged, rotation_step_deg=params.rotation_step_deg, max_shift_m=shift)
    shared, crit = rounds.shared_area(path, merged, k, al)
    f = figures(path, merged, al)
    t = f["transform"]
    placed = walk.with_start(t.tx_m, t.ty_m, t.rotation_rad)
    prior_run = run_footslam(placed, rounds.footslam_params(params, True), seed, merged, levels=False)
    evidence = (prior_run.log_evidence_nats - run[2]) / len(path)
    print(
        f"{label} against {k}: shared {shared}, crit {crit:.2f} bits; KL shared "
        f"{f['shared_kl']:.0f}, walk only {f['walk_only_kl']:.0f}, merge only "
        f"{f['merge_only_kl']:.0f} ({f['merge_only_hexes']} hexagons); gain {f['gain']:.3f} bits; "
        f"walk_kl {f['walk_kl']:.2f} bits; z {f['z']:.1f}; evidence {evidence:+.4f} nats/step",
        flush=True,
    )
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--particles", type=int, default=300)
    ap.add_argument("--cache", default="/tmp/turbo_criteria")
    args = ap.parse_args()
    os.makedirs(args.cache, exist_ok=True)
    fs = FootSlamParams(n_particles=args.particles)
    params = replace(TurboParams(), footslam=fs)
    for seed in (int(s) for s in args.seeds.split(",")):
        sim = simulate_office(args.steps, seed, n_walkers=4)
        kinds = [FAMILIES[(seed + k) % 4] for k in range(2)]
        walks = [w.walk for w in sim.walkers] + [
            simulate_building(kind, 1000 + 7 * seed + k, args.steps).walk for k, kind in enumerate(kinds)
        ]
        runs = [
            own_run(args.cache, f"s{seed}_n{args.steps}_p{args.particles}_w{i}", w, fs, seed * 10 + i)
            for i, w in enumerate(walks)
        ]
        order = rounds.entropy_order([m for _, m, _ in runs[:4]])
        merged, k = runs[order[0]][1], 1

        for i in order[1:]:
            t = report(
                f"seed {seed} office walk {i}", walks[i], runs[i], merged, k, params, seed * 10 + i + 100
            )
            merged = tm.sum_maps([merged, t.apply_map(runs[i][1])])
            k += 1
        for j, kind in enumerate(kinds):
            report(
                f"seed {seed} {kind} walk", walks[4 + j], runs[4 + j], merged, k, params, seed * 10 + j + 104
            )


if __name__ == "__main__":
    main()
