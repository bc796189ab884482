"""Parameters of map alignment (:func:`app.engine.alignment.align_maps`, paper 5.2.2) and of a rigid
map transform (:meth:`TransitionMap.transformed`), with the estimate of an alignment's memory and time
from the structure of its grid search (app/engine/alignment.py, app/engine/alignment_fft.py)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, ClassVar, Literal

from annotated_types import Ge, Gt, Le
from pydantic import Field
from pydantic.dataclasses import dataclass

from app.engine import params as pt
from app.engine.params import Int, JobEstimate, Real

#: The finest rotation step of a search, deg (3 600 rotations of the whole map).
MIN_ROTATION_STEP_DEG = 0.1
#: The largest coordinate of a pivot or translation, m.
MAX_COORD_M = 1e6
Coord = Annotated[Real, Ge(-MAX_COORD_M), Le(MAX_COORD_M)]


@dataclass(frozen=True, config=pt.CONFIG)
class AlignParams:
    """The grid search of :func:`app.engine.alignment.align_maps`: every rotation step about the pivot
    x every lattice translation within ``max_shift_m``, minimising ``metric``."""

    LABEL: ClassVar[str] = "alignment"

    metric: Annotated[
        Literal["relative_map_entropy", "relative_step_entropy_rate"],
        Field(
            description="score to minimise: relative map entropy (eq. 35/37) or relative step entropy rate "
            "(eq. 40)"
        ),
    ] = "relative_map_entropy"
    rotation_step_deg: Annotated[
        Real,
        Ge(MIN_ROTATION_STEP_DEG),
        Le(90),
        Field(description="rotation step of the search over the full circle, deg (1 deg: 360 rotations)"),
    ] = 1.0
    max_shift_m: Annotated[
        Real,
        Gt(0),
        Le(200),
        Field(description="translations searched: every lattice vector with |t| <= this, m (a disk)"),
    ] = 20.0
    pivot_m: Annotated[
        tuple[Coord, Coord],
        Field(
            description="rotation centre (x_m, y_m) in the moved map's frame, m (0, 0: a FootSLAM walk's "
            "start)"
        ),
    ] = (0.0, 0.0)
    units: Annotated[Literal["bits", "nats"], Field(description="unit of the scores")] = "bits"
    sub_cells: Annotated[
        Int,
        Ge(1),
        Le(4),
        Field(
            description="also search n x n shifts inside a lattice cell (the translations between lattice "
            "points; n^2 times the work): 2 places maps that only fit between lattice points"
        ),
    ] = 1

    @classmethod
    def from_dict(cls, data: Mapping | None) -> AlignParams:
        return pt.from_dict(cls, data)

    def to_dict(self) -> dict:
        return pt.to_dict(self)


@dataclass(frozen=True, config=pt.CONFIG)
class MapTransformParams:
    """A rigid transform of a map: rotate by ``rotation_rad`` about ``pivot_m``, then translate by
    (``tx_m``, ``ty_m``), re-discretised onto the grid (:meth:`TransitionMap.transformed`)."""

    LABEL: ClassVar[str] = "map transform"

    rotation_rad: Annotated[
        Real, Ge(-2 * math.pi), Le(2 * math.pi), Field(description="rotation, rad, counter-clockwise")
    ] = 0.0
    tx_m: Annotated[Coord, Field(description="translation along x after the rotation, m")] = 0.0
    ty_m: Annotated[Coord, Field(description="translation along y after the rotation, m")] = 0.0
    pivot_m: Annotated[tuple[Coord, Coord], Field(description="rotation centre (x_m, y_m), m")] = (0.0, 0.0)

    @classmethod
    def from_dict(cls, data: Mapping | None) -> MapTransformParams:
        return pt.from_dict(cls, data)

    def to_dict(self) -> dict:
        return pt.to_dict(self)


# -- cost estimate --------------------------------------------------------------------------------------
#: Bytes of one rotated copy of P per hexagon of P: align_maps keeps every rotation's map (q, r int64
#: and six float64 counts per hexagon), and re-discretising adds hexagons (up to twice as many).
_ROTATED_BYTES_PER_HEX = 2 * 64
#: Seconds per rotation and hexagon of P (rotating and re-discretising it) and per FFT cell and
#: channel of a rotation's cross-correlation: conservative figures from align_bench.py's maps
#: (bench/RESULTS.md, align_bench.py).
_SECONDS_PER_ROTATED_HEX = 8e-6
_SECONDS_PER_FFT_CELL = 2e-7
#: Channels of a rotation's FFT (six edges and the overlap indicator) and rotations done together.
_CHANNELS = 7
_ROTATION_CHUNK = 8


def rotation_count(rotation_step_deg: float) -> int:
    """Rotations of the full circle at this step (as app.engine.alignment.default_rotations_rad)."""
    return math.ceil(360.0 / rotation_step_deg - 1e-9)


def shift_box(max_shift_m: float, hex_radius_m: float) -> tuple[int, int]:
    """The lattice shifts (dq, dr) spanned by a disk of radius ``max_shift_m`` (its bounding box)."""
    s_r = int(math.floor(max_shift_m / (1.5 * hex_radius_m) + 1e-9))
    s_q = int(math.ceil(max_shift_m / (math.sqrt(3.0) * hex_radius_m) + s_r / 2.0))
    return 2 * s_q + 1, 2 * s_r + 1


def estimate(params: AlignParams, hex_radius_m: float, hexes_p: int, hexes_q: int) -> JobEstimate:
    """Memory (bytes) and time (seconds) of :func:`align_maps` of a map of ``hexes_p`` hexagons onto
    one of ``hexes_q``: one rotated copy of P and one cross-correlation per rotation (:func:`_search`)."""
    n_rot = rotation_count(params.rotation_step_deg)
    memory, seconds = _search(n_rot, params.max_shift_m, hex_radius_m, hexes_p, hexes_q)
    if params.sub_cells > 1:  # one search per shift inside the cell, one at a time; the best one's
        seconds *= int(params.sub_cells) ** 2  # score grid is held beside the next one's (at most 2x)
        memory *= 2
    advice = "a coarser rotation_step_deg, a smaller max_shift_m or fewer sub_cells"
    return JobEstimate(memory, seconds, advice, advice)


def estimate_path(
    rotation_step_deg: float,
    max_shift_m: float,
    hex_radius_m: float,
    path_steps: int,
    map_steps: int,
    rotations: int | None = None,
) -> JobEstimate:
    """Memory and time of :func:`app.engine.alignment.align_path` of a path of ``path_steps`` steps onto
    a map walked in ``map_steps`` steps: its coarse search builds the path's map at 2 x 2 sub-lattice
    offsets per rotation; the fine search about its six best candidates 7 rotations x 4 x 4 offsets."""
    hexes_p, hexes_q = walk_hexes(path_steps, hex_radius_m), walk_hexes(map_steps, hex_radius_m)
    n_coarse = 4 * (rotations if rotations is not None else rotation_count(rotation_step_deg))
    memory, seconds = _search(n_coarse, max_shift_m, hex_radius_m, hexes_p, hexes_q)
    _, fine = _search(6 * 7 * 16, 4 * hex_radius_m, hex_radius_m, hexes_p, hexes_q)
    advice = "a coarser rotation_step_deg or a smaller max_shift_m"
    return JobEstimate(memory, seconds + fine, advice, advice)


def walk_hexes(n_steps: int, hex_radius_m: float) -> int:
    """Hexagons a walk of ``n_steps`` steps visits at most, for an estimate: a 0.8 m stride crosses
    0.8 / (sqrt(3) R) edges on average, plus a margin (a 1 400-step office walk visits about 2 000
    hexagons of 0.5 m: 1.4 a step)."""
    return 1 + math.ceil(n_steps * (0.8 / (math.sqrt(3.0) * hex_radius_m) + 0.6))


def _side(hexes: int) -> int:
    """The side of a map's bounding box in hexagons, for an estimate: 1.5 times a square's (an office
    map of 2 000 hexagons spans about 87 x 53)."""
    return math.ceil(1.5 * math.sqrt(max(hexes, 1))) + 2


def _search(n_candidates: int, max_shift_m: float, hex_radius_m: float, hexes_p: int, hexes_q: int):
    """(bytes, seconds) of an FFT grid search of ``n_candidates`` moved copies of P over the lattice
    shifts within ``max_shift_m`` (app/engine/alignment_fft.py): every copy is kept; the score grid
    covers the shifts at which the maps can meet (at most the shift disk's box, at most both maps'
    boxes, :func:`_side`); one chunk
    of copies' FFT arrays over Q's box plus the shifts."""
    n_dq, n_dr = shift_box(max_shift_m, hex_radius_m)
    side_p, side_q = _side(hexes_p), _side(hexes_q)
    box_q, box_r = min(n_dq, side_p + side_q), min(n_dr, side_p + side_q)
    fft_cells = (side_q + box_q) * (side_q + box_r)
    grid = n_candidates * box_q * box_r * 8
    fft = 2 * (min(n_candidates, _ROTATION_CHUNK) + 1) * _CHANNELS * fft_cells * 8
    memory = n_candidates * hexes_p * _ROTATED_BYTES_PER_HEX + grid + fft
    per_candidate = hexes_p * _SECONDS_PER_ROTATED_HEX + _CHANNELS * fft_cells * _SECONDS_PER_FFT_CELL
    return int(memory), float(n_candidates * per_candidate)


def estimate_transform(hexes: int) -> JobEstimate:
    """Memory and time of moving one map of ``hexes`` hexagons (the map, its crossings and the result)."""
    return JobEstimate(
        int(4 * hexes * 64 + 2**20),
        float(1.0 + hexes * _SECONDS_PER_ROTATED_HEX),
        memory_advice="a smaller map",
        time_advice="a smaller map",
    )
