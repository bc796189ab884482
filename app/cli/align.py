"""`feetslam align P.json Q.json`: the rigid transform of map P that best fits map Q (paper 5.2.2).

Searches every rotation step about the pivot (default (0, 0), a FootSLAM map's start hexagon) and every
lattice translation within --max-shift-m (a disk), minimising the relative map entropy (eqs. 35/37) or
the relative step entropy rate (eq. 40); see app/engine/alignment.py. A progress bar on a terminal;
``--json`` prints the transform, score and profiles with the summary's figures (the aligned map's
entropies when it is written with ``--out``, wall time). Two maps of a multi-storey building (format 2)
are aligned in the plane folded onto one plane, then by the level offset of lowest eight-face relative
map entropy (app/engine/level_align.py): the output adds P's level offset and the height offset.
"""

from __future__ import annotations

import json
import math

from app.cli import UsageError, report
from app.cli import params as cli_params
from app.cli.entropy import load_map


def add_parser(sub) -> None:
    from app.engine.alignment_params import AlignParams

    p = sub.add_parser("align", help="best rotation + translation of map P onto map Q (relative entropy)")
    p.add_argument("p", metavar="P.json", help="the map to move (feetslam-hexmap file)")
    p.add_argument("q", metavar="Q.json", help="the map it is fitted to; the result is in Q's frame")
    p.add_argument("--out", metavar="ALIGNED.json", help="also write P moved into Q's frame to this file")
    report.add_output_options(p, "print transform, score, profiles and the summary as one JSON document")
    group = p.add_argument_group("alignment parameters (app/engine/alignment_params.py; the API's params)")
    p.set_defaults(func=run, param_options=cli_params.add_options(group, AlignParams))


def run(args) -> int:
    from app.engine import alignment, level_align, level_map
    from app.engine import transition_map as tm
    from app.engine.alignment_params import AlignParams

    params = cli_params.build(AlignParams, args, args.param_options)
    p_levels, q_levels = load_map(args.p, levels=True), load_map(args.q, levels=True)
    multi = not (p_levels.is_2d and q_levels.is_2d)
    p, q = p_levels.folded(), q_levels.folded()
    clock = report.Clock()
    with report.Bar(report.bar_wanted(args), 1.0, "align") as bar:
        try:
            result = alignment.align_maps(
                p,
                q,
                rotation_step_deg=params.rotation_step_deg,
                max_shift_m=params.max_shift_m,
                pivot_m=params.pivot_m,
                metric=params.metric,
                units=params.units,
                sub_cells=params.sub_cells,
                progress=lambda frac, stage: bar.update(round(frac, 3), stage),
            )
        except tm.MapMismatchError as exc:
            raise UsageError(f"{args.p} vs {args.q}: {exc}") from None
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    levels = _levels(p_levels, q_levels, result) if multi else None
    written, aligned = [], None
    if args.out:
        try:
            if levels is None:
                moved = alignment.apply_alignment(p, result)
                tm.save(moved, args.out)
                aligned = report.map_figures(moved, args.out)
            else:
                moved_levels = level_align.moved(
                    p_levels, levels.transform, levels.level_offset, levels.height_offset_m or 0.0
                )
                with open(args.out, "w", encoding="utf-8") as fh:
                    fh.write(level_map.dumps(moved_levels))
                aligned = {"path": args.out, **moved_levels.figures()}
        except OSError as exc:
            raise UsageError(f"{args.out}: cannot write the map: {exc.strerror or exc}") from None
        written.append({"path": args.out, "what": "map P moved into Q's frame"})
    doc = {
        "command": "align",
        **result.to_json_dict(),
        "levels": None
        if levels is None
        else {
            "level_offset": levels.level_offset,
            "height_offset_m": levels.height_offset_m,
            "score_bits": levels.score_bits,
            "scores_bits": {str(k): v for k, v in levels.scores_bits.items()},
        },
        "written": written,
        "aligned_map": aligned,
        "wall_time_s": clock.seconds(),
    }
    if args.json:
        print(json.dumps(doc))
        return 0
    if args.quiet:
        return 0
    px, py = result.pivot_m
    print(
        f"rotation: {math.degrees(result.rotation_rad):.3f} deg ({result.rotation_rad:.6f} rad) "
        f"about ({px:g}, {py:g}) m"
    )
    print(
        f"translation: tx = {result.tx_m:.3f} m, ty = {result.ty_m:.3f} m "
        f"(lattice shift dq = {result.dq}, dr = {result.dr})"
    )
    print(f"{result.metric.replace('_', ' ')}: {result.score:.6f} {result.units}")
    if levels is not None:
        height = "unknown" if levels.height_offset_m is None else f"{levels.height_offset_m:.2f} m"
        print(
            f"levels: P's level L is Q's level L {levels.level_offset:+d} (height offset {height}; "
            f"eight-face relative map entropy {levels.score_bits:.3f} bits)"
        )
    if aligned is not None and levels is None:
        print(report.written_line(written))
        print(report.map_line("moved map P", aligned))
    print(f"wall time: {doc['wall_time_s']:.1f} s")
    return 0


def _levels(p, q, result):
    """The level offset of multi-level maps P and Q given the plane's alignment ``result`` (rotation about
    its pivot, then the shift: as one Transform about the origin)."""
    from app.engine import level_align
    from app.engine.turbo.model import Transform

    c, s = math.cos(result.rotation_rad), math.sin(result.rotation_rad)
    px, py = result.pivot_m
    t = Transform(
        result.rotation_rad, px - (c * px - s * py) + result.tx_m, py - (s * px + c * py) + result.ty_m
    )
    return level_align.align_levels(p, q, transform=t)
