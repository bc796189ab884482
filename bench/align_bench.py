"""Benchmark of map alignment (app/engine/alignment.py): FFT grid search against brute force.

Two 2,000-hexagon maps (2,105 and 2,038 hexagons) of one 130 m x 40 m office building: two different
walks, the second in its own frame, rotated by 123 deg and started 12 m along the corridor. The search
is 360 rotations (1 deg) x every lattice translation within 20 m (a disk, 1,945 vectors at R = 0.5 m).
Prints the FFT search time (best and median of --repeats runs, after one warm-up run that loads numba's
cache), the share of it spent rotating P (app/engine/alignment_rotate.py; TransitionMap.transformed, which
gives the same maps, timed alongside), the recovered transform, how far the search's 8 best grid points
are from the definition (transformed P, entropy module), the brute-force time per grid point
(timed on --brute-rotations rotations with every translation, then extrapolated to the full grid
unless --full-brute-force) and the speed ratio.

    .venv/bin/python bench/align_bench.py [--repeats 5] [--brute-rotations 2] [--full-brute-force]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from app.engine import alignment, alignment_rotate
from app.engine.transition_map import TransitionMap

TRUE_ROTATION_DEG = 123.0
TRUE_START_M = (12.0, 0.0)


def building(seed: int, width_m: float = 130.0, height_m: float = 40.0) -> dict:
    """A corridor loop with rooms of irregular widths on both sides of both long corridors, desks fixed."""
    rng = np.random.default_rng(seed)
    rooms = []
    for y, outward in ((0.0, -1.0), (height_m, 1.0)):
        for side in (outward, -outward):
            x = 0.5
            while True:
                w = rng.uniform(3.0, 6.0)
                if x + w > width_m - 0.5:
                    break
                door = np.array([x + rng.uniform(0.8, w - 0.8), y])
                depth = rng.uniform(3.0, 5.0) if side == outward else rng.uniform(2.5, 0.45 * height_m)
                desks = [
                    np.array([rng.uniform(x + 0.5, x + w - 0.5), y + side * rng.uniform(1.5, depth)])
                    for _ in range(3)
                ]
                rooms.append((door, np.array([0.0, side]), desks))
                x += w
    return {"width_m": width_m, "height_m": height_m, "rooms": rooms}


def walk(b: dict, rng: np.random.Generator, start_x_m: float = 0.0, laps: int = 2, p_room: float = 0.9):
    """Positions (n, 2) of a walk around the corridor loop from (start_x_m, 0), visiting rooms' desks."""
    width, height = b["width_m"], b["height_m"]
    pts = [np.array([start_x_m, 0.0])]

    def go(target):
        a = pts[-1]
        d = np.asarray(target, float) - a
        n = max(1, math.ceil(math.hypot(*d) / 0.7))
        pts.extend(a + d * i / n for i in range(1, n + 1))

    for _ in range(laps):
        for corner in ((width, 0.0), (width, height), (0.0, height), (0.0, 0.0), (start_x_m, 0.0)):
            a, c = pts[-1].copy(), np.asarray(corner)
            length = math.hypot(*(c - a))
            if length < 1e-9:
                continue
            u = (c - a) / length
            normal = np.array([-u[1], u[0]])
            doors = [
                ((door - a) @ u, door, inward, desks)
                for door, inward, desks in b["rooms"]
                if abs((door - a) @ normal) < 1e-9 and 0 < (door - a) @ u < length
            ]
            for _, door, inward, desks in sorted(doors, key=lambda t: t[0]):
                go(door)
                if rng.random() < p_room:
                    go(door + inward)
                    for desk in desks[: rng.integers(1, 4)]:
                        go(desk)
                    go(door + inward)
                    go(door)
            go(c)
    xy = np.array(pts)
    return xy + rng.normal(0.0, 0.08, xy.shape)


def bench_maps() -> tuple[TransitionMap, TransitionMap]:
    """(P, Q): Q from walk 0 in the building frame, P from walk 1 in its own rotated, shifted frame."""
    b = building(1)
    q = TransitionMap.from_path(walk(b, np.random.default_rng(0)))
    xy = walk(b, np.random.default_rng(1), start_x_m=TRUE_START_M[0])
    th = math.radians(TRUE_ROTATION_DEG)
    rot_inv = np.array([[math.cos(th), math.sin(th)], [-math.sin(th), math.cos(th)]])
    p = TransitionMap.from_path((xy - np.array(TRUE_START_M)) @ rot_inv.T)
    return p, q


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--brute-rotations", type=int, default=2)
    parser.add_argument("--full-brute-force", action="store_true")
    args = parser.parse_args()

    p, q = bench_maps()
    dq, dr, mask = alignment.lattice_shifts(20.0, p.hex_radius_m)
    n_rot = len(alignment.default_rotations_rad(1.0))
    n_shift = int(mask.sum())
    print(f"maps: P {p.n_hexes} hexagons, Q {q.n_hexes} hexagons (R = {p.hex_radius_m} m)")
    print(f"grid: {n_rot} rotations x {n_shift} translations (|t| <= 20 m) = {n_rot * n_shift:,} points")

    alignment.align_maps(p, q)  # warm-up: numba cache load, FFT plans
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        result = alignment.align_maps(p, q)
        times.append(time.perf_counter() - t0)
    best_s, median_s = min(times), statistics.median(times)
    print(f"FFT search: best {best_s:.3f} s, median {median_s:.3f} s over {args.repeats} runs")
    rotations = alignment.default_rotations_rad(1.0)
    fast_times, rot_times = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        alignment_rotate.rotated_maps(p, rotations)
        fast_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for a in rotations:
            p.transformed(float(a))
        rot_times.append(time.perf_counter() - t0)
    print(
        f"  of which rotating P {n_rot} times (alignment_rotate, as the search): best {min(fast_times):.3f} s"
    )
    print(f"  (the same {n_rot} rotations by TransitionMap.transformed: best {min(rot_times):.3f} s)")
    rot_err = (math.degrees(result.rotation_rad) - TRUE_ROTATION_DEG + 180) % 360 - 180
    t_err = math.hypot(result.tx_m - TRUE_START_M[0], result.ty_m - TRUE_START_M[1])
    print(
        f"found: rotation {math.degrees(result.rotation_rad):.1f} deg, t = ({result.tx_m:.3f}, "
        f"{result.ty_m:.3f}) m, {result.metric} = {result.score:.6f} {result.units} "
        f"(FFT {result.search_score:.6f}); error {rot_err:+.1f} deg, {t_err:.3f} m"
    )

    # The search's 8 best grid points against the definition: P rotated by TransitionMap.transformed,
    # shifted, scored by app.engine.entropy (what brute force computes at each point).
    grid = alignment.align_maps(p, q, return_grid=True).grid
    flat = np.where(np.isfinite(grid.scores), grid.scores, np.inf).ravel()
    worst = 0.0
    for cell in np.argsort(flat, kind="stable")[: alignment.DEFAULT_TOP_K]:
        a, i, j = np.unravel_index(cell, grid.scores.shape)
        moved = p.transformed(float(grid.rotations_rad[a]))
        exact = alignment.exact_score(
            alignment._shifted(moved, int(grid.dq[i]), int(grid.dr[j])), q, result.metric
        )
        worst = max(worst, abs(flat[cell] - exact) / abs(exact))
    top = alignment.DEFAULT_TOP_K
    print(f"best {top} grid points, FFT vs definition: largest relative difference {worst:.1e}")

    if not args.full_brute_force:
        rotations = rotations[:: max(1, n_rot // args.brute_rotations)][: args.brute_rotations]
    t0 = time.perf_counter()
    alignment.align_maps(p, q, rotations_rad=rotations, method="brute_force")
    brute_s = time.perf_counter() - t0
    per_point_s = brute_s / (len(rotations) * n_shift)
    full_s = per_point_s * n_rot * n_shift
    how = "measured" if args.full_brute_force else f"extrapolated from {len(rotations)} rotations"
    print(f"brute force: {per_point_s * 1e6:.0f} us per point, full grid {full_s:.0f} s ({how})")
    print(f"speed-up FFT vs brute force: {full_s / best_s:.0f}x (best), {full_s / median_s:.0f}x (median)")


if __name__ == "__main__":
    main()
