"""A site map's walk joins done in process, as the service's join job does them (issue 21 item 2), on
the office and on the generated buildings: placement, cost and who was left out, per building.

    .venv/bin/python bench/site_map_joins.py [--set tuning|validation] [--buildings 4] [--walks 5]
        [--steps 600] [--particles 10000] [--office-seed N] [--merge-param key=value ...] [--json PATH]

Per building: ``--walks`` walkers (:func:`~app.engine.sim.simulate_building_walkers`; the tuning set
is office seed 7 (or ``--office-seed``, odd ones) and building seeds 1000.., the validation set office
seed 8 (even ones) and seeds 2000..; the building families in turn). Each walk's own FootSLAM run,
then, as ``app/jobs/site_map_join.py``: the first walk's map founds the site map; every other walk's
own path is aligned to the site map (:func:`app.engine.merge.align_to`, eq. 35/37, with
``MergeParams`` and the ``--merge-param`` changes) and, if it fits, localised by one FootSLAM run with
the site map as prior (eq. 18) from that pose (:func:`app.engine.localize.localising_run`), whose map
is added to the site map.

Figures: every merged walk's site-frame path (the founder's own path, the others' localised paths)
fitted to the truth by **one** rigid transform, mean distance per walk; the join's cost as (alignment +
localising run) over the walk's own run, wall times measured here, one after the other; the final site
map's entropy (eq. 26); the walks left out with their scores; and a rebuild as the service's rebuild
job makes it (every walk's own map and path in one ``merge.merge_maps``), fitted the same way.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from app.engine import entropy, merge
from app.engine import transition_map as tm
from app.engine.footslam import FootSlamParams, run_footslam
from app.engine.localize import LocalizeParams, localising_run
from app.engine.rigid_fit import fit_paths, rigid_fit_2d
from app.engine.sim import simulate_building_walkers, simulate_office
from app.engine.sim.buildings import family_of

SETS = {"tuning": (7, 1000), "validation": (8, 2000)}


def _buildings(which: str, n: int, walks: int, steps: int, office_seed: int | None = None):
    """(name, walks, truths in one building frame) for the office and ``n - 1`` generated buildings."""
    default_office, first = SETS[which]
    office_seed = default_office if office_seed is None else office_seed
    sim = simulate_office(steps, office_seed, n_walkers=walks)
    out = [
        (f"office {office_seed}", [w.walk for w in sim.walkers], [w.truth.positions_m() for w in sim.walkers])
    ]
    for seed in range(first, first + n - 1):
        kind = family_of(seed)
        sims = simulate_building_walkers(kind, seed, steps, walks)
        out.append((f"{kind} {seed}", [s.walk for s in sims], [s.truth.positions_m() for s in sims]))
    return out


def _foreign(which: str, n: int, steps: int, fsp: FootSlamParams) -> list[merge.Contribution]:
    """Walker 0 of ``n`` generated buildings of the set (seeds 1000.. or 2000..), each with its own
    FootSLAM map and path: walks of other buildings that a site map must leave out."""
    first = SETS[which][1]
    out = []
    for seed in range(first, first + n):
        (sim,) = simulate_building_walkers(family_of(seed), seed, steps, 1)
        own = run_footslam(sim.walk, fsp, seed=seed)
        out.append(merge.Contribution(own.accumulated_map, own.best_path))
    return out


def join_building(
    walks, truths, fsp: FootSlamParams, mp: merge.MergeParams, seed: int, foreign=(), loc_fsp=None
) -> dict:
    """Join the walks one by one into a site map; the figures of the module docstring. Each foreign
    contribution is aligned to every version of the site map (scored, never merged)."""
    site = None
    paths, fitted_truths, rows, owns, scores, foreign_rows = [], [], [], [], [], []
    for i, walk in enumerate(walks):
        t0 = time.perf_counter()
        own = run_footslam(walk, fsp, seed=seed * 100 + i)
        own_s = time.perf_counter() - t0
        owns.append(own)
        if site is None:
            site = own.accumulated_map
            paths.append(own.best_path[:, :2])
            fitted_truths.append(truths[i])
            rows.append({"walk": i, "merged": True, "own_s": own_s, "founds": True})
            continue
        for f, c in enumerate(foreign):
            fj = merge.align_to(c, site, len(paths), mp, merged_scores=scores)
            limit = merge.score_limit_bits(mp, scores)
            foreign_rows.append({"foreign": f, "before_walk": i, "versions": len(paths),
                                 "per_hex_bits": fj.per_shared_hex_bits, "shared": fj.shared_hexes,
                                 "limit_bits": limit, "merged": fj.merged})  # fmt: skip
        t0 = time.perf_counter()
        joined = merge.align_to(
            merge.Contribution(own.accumulated_map, own.best_path), site, len(paths), mp, merged_scores=scores
        )
        align_s = time.perf_counter() - t0
        row = {"walk": i, "own_s": own_s, "align_s": align_s, "shared": joined.shared_hexes,
               "per_hex_bits": joined.per_shared_hex_bits,
               "limit_bits": merge.score_limit_bits(mp, scores)}  # fmt: skip
        if joined.transform is None:
            moved = joined.best_transform.apply_points(own.best_path[:, :2])
            rows.append({**row, "merged": False, "reason": joined.reason, "moved": moved, "truth": truths[i]})
            continue
        (pose,) = joined.transform.apply_poses(own.best_path[:1])
        sigma_deg = joined.heading_sigma_deg if joined.heading_sigma_deg is not None else 3.0
        t0 = time.perf_counter()
        res, _ = localising_run(
            walk, site, tuple(float(v) for v in pose), math.radians(sigma_deg),
            LocalizeParams(footslam=loc_fsp or fsp), seed * 100 + 50 + i,
        )  # fmt: skip
        loc_s = time.perf_counter() - t0
        site = tm.sum_maps([site, res.accumulated_map])
        scores.append(float(joined.per_shared_hex_bits))
        paths.append(res.best_path[:, :2])
        fitted_truths.append(truths[i])
        rows.append({**row, "merged": True, "localise_s": loc_s, "join_runs": (align_s + loc_s) / own_s})
    fit, errors = fit_paths(paths, fitted_truths)
    for row, e, path, truth in zip(
        [r for r in rows if r["merged"]], errors, paths, fitted_truths, strict=True
    ):
        row["error_m"] = e
        row["alone_m"] = rigid_fit_2d(path, truth).mean_error_m  # its shape: fitted by itself
    for row in rows:  # a walk left out: its own path where its best alignment put it, by the same fit
        if not row["merged"]:
            xy = fit.apply(row.pop("moved"))
            row["would_be_error_m"] = float(np.hypot(*(xy - row.pop("truth")).T).mean())
    # a rebuild as the service's rebuild job makes it: every walk's own map and path, one merge_maps
    t0 = time.perf_counter()
    rebuilt = merge.merge_maps([merge.Contribution(o.accumulated_map, o.best_path) for o in owns], mp)
    rebuild_s = time.perf_counter() - t0
    kept = [i for i, out in enumerate(rebuilt.outcomes) if out.merged]
    rb_paths = [rebuilt.outcomes[i].transform.apply_points(owns[i].best_path[:, :2]) for i in kept]
    rebuild = {
        "merged": kept,
        "errors_m": fit_paths(rb_paths, [truths[i] for i in kept])[1] if kept else [],
        "map_entropy_bits": float(entropy.map_entropy(rebuilt.merged)) if rebuilt.merged else None,
        "wall_s": rebuild_s,
    }
    return {
        "rows": rows,
        "map_entropy_bits": float(entropy.map_entropy(site)),
        "hexes": site.n_hexes,
        "rebuild": rebuild,
        "foreign": foreign_rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", choices=sorted(SETS), default="tuning")
    ap.add_argument("--buildings", type=int, default=4)
    ap.add_argument("--walks", type=int, default=5)
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--particles", type=int, default=10000)
    ap.add_argument("--office-seed", type=int, default=None, help="another office seed than the set's")
    ap.add_argument("--merge-param", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--foreign", type=int, default=0, help="walks of this many other buildings scored")
    ap.add_argument("--localise-particles", type=int, default=None, help="the localising runs' particles")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    changes = {k: json.loads(v) for k, v in (p.split("=", 1) for p in args.merge_param)}
    mp = merge.MergeParams.from_dict({**merge.MergeParams().to_dict(), **changes})
    fsp = FootSlamParams(n_particles=args.particles)
    print(f"set {args.set}, {args.buildings} buildings x {args.walks} walks x {args.steps} steps, "
          f"{args.particles} particles, merge params {changes or 'default'}")  # fmt: skip
    out, all_err, all_cost, left = [], [], [], 0
    foreign = _foreign(args.set, args.foreign, args.steps, fsp)
    for b, (name, walks, truths) in enumerate(
        _buildings(args.set, args.buildings, args.walks, args.steps, args.office_seed)
    ):
        loc = FootSlamParams(n_particles=args.localise_particles) if args.localise_particles else None
        got = join_building(
            walks, truths, fsp, mp, seed=b + 1, foreign=foreign if b == 0 else (), loc_fsp=loc
        )
        got["building"] = name
        out.append(got)
        for r in got["rows"]:
            state = "founds" if r.get("founds") else ("merged" if r["merged"] else "LEFT OUT")
            extra = "" if r.get("founds") else (
                f" align {r['align_s']:.2f} s, shared {r['shared']}, {r['per_hex_bits']:.2f} bits/hex"
                f" (limit {r['limit_bits']:.2f})"
            )  # fmt: skip
            if r["merged"] and not r.get("founds"):
                extra += f", localise {r['localise_s']:.2f} s, join {r['join_runs']:.2f} runs"
                all_cost.append(r["join_runs"])
            if r["merged"]:
                extra += f", error {r['error_m']:.2f} m (alone {r['alone_m']:.2f})"
                all_err.append(r["error_m"])
            else:
                left += 1
                extra += f", would be {r['would_be_error_m']:.2f} m off"
            print(f"  {name:12s} walk {r['walk']}: {state:8s} own {r['own_s']:.2f} s{extra}")
        errs = [r["error_m"] for r in got["rows"] if r["merged"]]
        print(f"  {name:12s} mean error {np.mean(errs):.2f} m, worst {max(errs):.2f} m, "
              f"site map {got['map_entropy_bits']:.3f} bits, {got['hexes']} hexes")  # fmt: skip
        for i in sorted({r["before_walk"] for r in got["foreign"]}):
            fr = [r for r in got["foreign"] if r["before_walk"] == i]
            print(
                f"  {name:12s} foreign walks where walk {i} joins {fr[0]['versions']} merged "
                f"(limit {fr[0]['limit_bits']:.2f}): "
                + ", ".join(f"{r['per_hex_bits']:.2f}{' MERGED' if r['merged'] else ''}" for r in fr)
            )
        rb = got["rebuild"]
        if rb["errors_m"]:
            print(f"  {name:12s} rebuild (own maps, one merge_maps): {len(rb['merged'])} merged, mean "
                  f"error {np.mean(rb['errors_m']):.2f} m, worst {max(rb['errors_m']):.2f} m, "
                  f"{rb['map_entropy_bits']:.3f} bits, {rb['wall_s']:.1f} s")  # fmt: skip
    print(f"overall: mean error {np.mean(all_err):.2f} m, worst {max(all_err):.2f} m, walks left out "
          f"{left}, join cost {min(all_cost):.2f}-{max(all_cost):.2f} runs "
          f"(median {np.median(all_cost):.2f})")  # fmt: skip
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
