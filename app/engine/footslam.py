"""FootSLAM: the Rao-Blackwellized particle filter that learns a hexagon transition map (paper section 2).

Model (paper 2.1-2.3, FootSLAM reference). Every particle carries a pose, its own odometry error
state and its own transition map. The error state is a heading offset ``theta`` doing a Gaussian
random walk per step (``heading_rw_sigma_rad``), a stride scale-factor error ``s`` drawn once per
particle (``scale_sigma_frac``) and additive white 2-D noise per step (``step_noise_sigma_m``). The
particle's own step is ``(1 + s) R(theta) z_k + n_k`` for the measured step ``z_k``; it moves by it
and counts every hexagon edge the step crosses, symmetrically (C_ij = C_ji). The weight update is
eq. (18): the product over the crossed edges of (C_ij + alpha) / (C_i + 6 alpha) from the particle's
counts *before* this step (a step inside one hexagon multiplies by 1), each factor divided by
``crossing_reference_prob``. With 1 that is eq. 18 as printed; it favours particles that cross
fewer edges in new territory (every crossing there costs about 1/6 against 1 for not crossing),
so the static scale factors collapse onto the smallest drawn and maps shrink (measured on the
office simulator: best-path errors of 2-6 m at 10 000 particles). The default 1/6 (the map-free
uniform transition probability) makes each factor a likelihood ratio against a uniform random
walk: particles whose step counts differ only in the number of unmapped crossings are no longer
told apart, and revisits still reward matching transitions. An optional prior map (Turbo
FeetSLAM) adds ``prior_weight`` times its counts to C_ij and C_i in that formula; it is not part of
the maps the filter outputs. Log-weights; systematic resampling when the effective sample size
drops below ``ess_threshold_frac * n_particles``. All randomness comes from one seeded
``numpy.random.Generator``, drawn vectorised per step outside the kernels (the per-step noise as
raw 64-bit words, which the kernel turns into normals: :mod:`app.engine.normal`), so a seed gives
the same map and path whatever the number of numba threads.

Map sharing (gmapping's ``harray2d`` as a three-level persistent tree, copy-on-write):

- a particle's *root*: a small open-addressing hash (16 slots, load <= 1/2, grown for all
  particles at once when one needs more) from a *block* coordinate (32 x 32 hexagons,
  ``q >> 5, r >> 5``) to a *node*;
- *nodes* (one global pool): 8 x 8 indices of *leaves*; a leaf ("patch", global pool) holds
  4 x 4 hexagons x 6 edge counts as uint16 (particle counts are integers; 65535 crossings of one
  edge by one particle at most, an OverflowError beyond: half the bytes of int32 to copy).

Resampling overwrites the roots of the dropped particles with their ancestors' (a fixed cost of
16 slots per dropped particle; survivors keep their slot). Nothing is copied until a particle
writes: every node and leaf carries an owner *token*, a particle writes in place only what
carries its own token and copies anything else first. A particle that is its ancestor's only copy
keeps the token; copies of an ancestor drawn twice or more get fresh tokens. So copies share their
whole map, a step costs O(crossings) whatever the walk's length, and memory is the union of the
distinct versions of patches (about particles x patches written since lineages split), not
particles x full map. Unreachable nodes and leaves are reclaimed by mark-and-sweep from the roots
when a free stack runs dry (the node pool grows when more than a quarter of it is live, the
others at half: nodes ran dry first and set the number of sweeps). Paths are shared the
same way: a pool of poses with parent links, the particle holding its newest pose; the poses on
no particle's path are swept when the pool runs out.

Parallelism: one numba ``prange`` over fixed chunks of 128 particles does the whole step
(propagation, exact edge crossings with ``hexgrid.crossings_kernel`` from the hexagon the previous
step ended in, never re-rounding a pose, eq. 18 from the counts before the step, the count
updates and the pose append). Ownership makes writes race-free: a particle only writes what it
owns or allocates from its chunk's own free stacks, and shared structures are read-only. The
chunks do not depend on the thread count, so neither does the result. Weight normalisation and
the per-patch sums of the accumulated map are parallel over the same fixed chunks / patches;
resampling and collection are sequential.

Accumulated map (eq. 9) without touching particles x map: the weight of a node is the sum of the
normalised weights of the particles whose root names it, the weight of a leaf the sum over the
nodes naming it, and the accumulated counts the sum over live leaves of weight x counts, grouped by
patch coordinate. Its hexagons are those with positive accumulated counts plus the start hexagon
(the hexagons visited up to that step, Figs. 9-10). The entropy time series (map entropy eq. 26/28
and step entropy rate eq. 32, in bits, see erratum 1 of the reference README) is computed this way
every ``entropy_stride_steps`` steps (default 40: at 10 000 particles one point costs about
12 ms, three to four steps of the filter, so 40 keeps the series near 10 % of the filter's time;
20 was measured at 21 %), at step 0 (the unvisited start hexagon: -7.0403 bits and log2 6 bits)
and at the last step; snapshots (Fig. 11) likewise at the requested steps. Weights used: the
normalised weights after the step's update, before resampling.

Headings: the walk's measured heading of step k is the direction of its step vector (a zero-length
step keeps the previous one); a particle's pose heading is that plus its offset ``theta``. The
filter works in the frame of ``Walk.positions_m()`` (the start pose applied) and starts every
particle at the known start pose (``initial_position_sigma_m`` / ``initial_heading_sigma_rad``
spread it, for Turbo FeetSLAM rounds that start from an estimated pose).
"""

from __future__ import annotations

import dataclasses
import math
import mmap
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numba
import numpy as np
from numba import njit, prange

from app.engine import entropy, hexgrid
from app.engine import resampling as rs
from app.engine.normal import normal_from_word
from app.engine.transition_map import DEFAULT_ALPHA, MapMismatchError, TransitionMap

# -- map tree geometry ----------------------------------------------------------------------------------
LEAF_SHIFT = 2  #: a leaf (patch) holds 2**2 x 2**2 hexagons
LEAF_SIDE = 1 << LEAF_SHIFT
LEAF_HEXES = LEAF_SIDE * LEAF_SIDE
LEAF_LEN = LEAF_HEXES * 6
NODE_SHIFT = 3  #: a node holds 2**3 x 2**3 leaves
NODE_SIDE = 1 << NODE_SHIFT
NODE_CHILDREN = NODE_SIDE * NODE_SIDE
BLOCK_SHIFT = LEAF_SHIFT + NODE_SHIFT  #: a root entry (block) covers 32 x 32 hexagons
EMPTY_KEY = np.iinfo(np.int64).min
_HASH_MUL = np.int64(-7046029254386353131)  # 0x9E3779B97F4A7C15 (Fibonacci hashing) as int64
_KEY_SCALE = np.int64(2**32)
MAX_COUNT = 65535  #: counts are uint16: at most this many crossings of one edge by one particle
CHUNK_PARTICLES = 128  #: particles per chunk of the parallel step (fixed: results do not depend on threads)
MAX_CHUNKS = 64
DEAL_RUN = 64  #: free rows are dealt to the chunks in runs of this many (no two threads write one cache line)


# -- parameters, status and result ------------------------------------------------------------------
@dataclass(frozen=True)
class FootSlamParams:
    """Every filter parameter, with its default. Build from JSON with :meth:`from_dict`.

    Error model defaults were tuned on the office simulator (``app.engine.simulate``).
    """

    #: particles of the filter (the paper uses 10 000)
    n_particles: int = 10_000
    #: hexagon radius R, centre to vertex (paper 5.1.1: 0.5 m)
    hex_radius_m: float = 0.5
    #: Dirichlet prior count per edge, alpha_ij of eq. 18 (paper: 0.8)
    alpha: float = DEFAULT_ALPHA
    #: standard deviation of the per-step increment of the heading-offset random walk
    heading_rw_sigma_rad: float = math.radians(0.3)
    #: standard deviation of the initial heading offset (0: the start heading is known)
    initial_heading_sigma_rad: float = 0.0
    #: standard deviation of the start position per axis (0: the start is known; Turbo FeetSLAM
    #: rounds >= 1 start from an estimated pose and let the prior map correct it)
    initial_position_sigma_m: float = 0.0
    #: standard deviation of the stride scale-factor error, drawn once per particle (fraction of a step)
    scale_sigma_frac: float = 0.02
    #: standard deviation of the additive white noise on each step, per axis
    step_noise_sigma_m: float = 0.02
    #: each crossing's eq. 18 factor is divided by this reference probability; 1 gives eq. 18 exactly.
    #: The default 1/6 (the uniform, map-free transition probability) makes the weight a likelihood
    #: ratio against a uniform random walk, which removes the bias of eq. 18 towards particles that
    #: cross fewer edges (shrunk scale, grid-aligned headings); see the module docstring.
    crossing_reference_prob: float = 1.0 / 6.0
    #: resample when the effective sample size falls below this fraction of n_particles. 0.3: fewer
    #: resamplings keep more distinct early histories for the loop closures to choose from; on 40
    #: office walks (seeds 1-40) the best path's mean error was 1.07 m at 0.3, 1.21 m at 0.5 and
    #: 1.27 m at 0.7 (bench/footslam_accuracy.py)
    ess_threshold_frac: float = 0.3
    #: resampling scheme (see app.engine.resampling.SCHEMES)
    resampling: str = "systematic"
    #: the entropy time series is computed every this many steps (and at step 0 and the last step)
    entropy_stride_steps: int = 40
    #: steps at which to keep a snapshot of the accumulated map (0 = before the first step)
    snapshot_steps: tuple[int, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "snapshot_steps", tuple(self.snapshot_steps))
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        _check_int(self, "n_particles", 1, 10_000_000)
        for name, lo, open_lo in (
            ("hex_radius_m", 0.0, True),
            ("alpha", 0.0, True),
            ("heading_rw_sigma_rad", 0.0, False),
            ("initial_heading_sigma_rad", 0.0, False),
            ("initial_position_sigma_m", 0.0, False),
            ("scale_sigma_frac", 0.0, False),
            ("step_noise_sigma_m", 0.0, False),
            ("crossing_reference_prob", 0.0, True),
        ):
            _check_float(self, name, lo, open_lo)
        if self.scale_sigma_frac > 0.5:
            raise ValueError(f"scale_sigma_frac must be at most 0.5, got {self.scale_sigma_frac!r}")
        _check_float(self, "ess_threshold_frac", 0.0, False)
        if self.ess_threshold_frac > 1.0:
            raise ValueError(f"ess_threshold_frac must be between 0 and 1, got {self.ess_threshold_frac!r}")
        if self.resampling not in rs.SCHEMES:
            raise ValueError(f"resampling must be one of {', '.join(rs.SCHEMES)}, got {self.resampling!r}")
        _check_int(self, "entropy_stride_steps", 1, 10**9)
        for s in self.snapshot_steps:
            if isinstance(s, bool) or not isinstance(s, int | np.integer) or s < 0:
                raise ValueError(f"snapshot_steps must be non-negative integers, got {s!r}")
        object.__setattr__(self, "snapshot_steps", tuple(sorted({int(s) for s in self.snapshot_steps})))

    @classmethod
    def from_dict(cls, data: Mapping | None) -> FootSlamParams:
        """Parameters from a JSON-like dict; unknown keys or bad values raise ValueError naming the field."""
        data = dict(data or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"unknown FootSLAM parameter {unknown[0]!r}; known: {', '.join(sorted(names))}")
        if "snapshot_steps" in data:
            steps = data["snapshot_steps"]
            if not isinstance(steps, list | tuple):
                raise ValueError(f"snapshot_steps must be a list of step indices, got {steps!r}")
            data["snapshot_steps"] = tuple(steps)
        return cls(**data)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["snapshot_steps"] = list(self.snapshot_steps)
        return d


def _check_int(obj, name: str, lo: int, hi: int) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= v <= hi:
        raise ValueError(f"{name} must be an integer between {lo} and {hi}, got {v!r}")
    object.__setattr__(obj, name, int(v))


def _check_float(obj, name: str, lo: float, open_lo: bool) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
        raise ValueError(f"{name} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v) or v < lo or (open_lo and v == lo):
        raise ValueError(f"{name} must be a finite number {'>' if open_lo else '>='} {lo:g}, got {v!r}")
    object.__setattr__(obj, name, v)  # ints from JSON become floats (one numba specialisation)


@dataclass(frozen=True)
class StepStatus:
    """What one filter step reports: its index (1-based), the walk length, the ESS after the update."""

    step: int
    n_steps: int
    ess: float
    resampled: bool


#: dtype of :attr:`FootSlamResult.entropy_series`
ENTROPY_SERIES_DTYPE = np.dtype(
    [
        ("step", np.int64),
        ("map_entropy_bits", np.float64),
        ("step_entropy_rate_bits", np.float64),
        ("hexes", np.int64),
    ]
)


@dataclass
class FootSlamResult:
    """Filter outputs after ``steps_done`` steps (all of the walk unless it was stopped early).

    ``best_path`` and ``mean_path`` are (steps_done + 1, 3) arrays of x_m, y_m, heading_rad; ``ess``
    is (steps_done,); ``entropy_series`` a structured array (:data:`ENTROPY_SERIES_DTYPE`).
    """

    accumulated_map: TransitionMap
    best_map: TransitionMap
    best_path: np.ndarray
    mean_path: np.ndarray
    entropy_series: np.ndarray
    snapshots: dict[int, TransitionMap]
    ess: np.ndarray
    weights: np.ndarray
    best_particle: int
    steps_done: int
    n_steps: int
    resample_steps: np.ndarray
    #: log of the filter's estimate of the marginal likelihood of the steps (nats): the product over
    #: resampling epochs of the mean unnormalised weight. Its weights are eq. 18 factors divided by
    #: ``crossing_reference_prob``, so it is a likelihood ratio against a uniform random walk; runs of
    #: one walk with one prior but different start poses compare by it (Turbo FeetSLAM's candidates).
    log_evidence_nats: float = 0.0
    #: the best particle's stride scale-factor error s (its steps are (1 + s) R z)
    best_scale_error_frac: float = 0.0
    timings_s: dict[str, float] = field(default_factory=dict)


# -- numba kernels: hashing and lookups -------------------------------------------------------------
@njit(cache=True, inline="always")
def _key(a, b):
    return a * _KEY_SCALE + b


@njit(cache=True, inline="always")
def _slot(key, mask):
    h = key * _HASH_MUL
    h ^= h >> 29
    return h & mask


@njit(cache=True, inline="always")
def _child_index(q, r):
    return ((q >> LEAF_SHIFT) & (NODE_SIDE - 1)) * NODE_SIDE + ((r >> LEAF_SHIFT) & (NODE_SIDE - 1))


@njit(cache=True, inline="always")
def _local_offset(q, r):
    return (((q & (LEAF_SIDE - 1)) * LEAF_SIDE) + (r & (LEAF_SIDE - 1))) * 6


@njit(cache=True, inline="always")
def _root_slot(root_keys, m, bkey):
    """Slot of block ``bkey`` in particle m's root, or -(free slot) - 1 where it would be inserted."""
    mask = root_keys.shape[1] - 1
    s = _slot(bkey, mask)
    while True:
        k = root_keys[m, s]
        if k == bkey:
            return s
        if k == EMPTY_KEY:
            return -s - 1
        s = (s + 1) & mask


@njit(cache=True, inline="always")
def _new_blocks(m, bq, br, bk, n, off_q, off_r, root_keys, seen):
    """Number of distinct blocks the 2n count writes of this step would add to particle m's root
    (``seen``: scratch of at least 2n entries)."""
    count = 0
    for j in range(2 * n):
        hq = bq[j // 2]
        hr = br[j // 2]
        if j % 2 == 1:
            hq += off_q[bk[j // 2]]
            hr += off_r[bk[j // 2]]
        bkey = _key(hq >> BLOCK_SHIFT, hr >> BLOCK_SHIFT)
        if _root_slot(root_keys, m, bkey) >= 0:
            continue
        dup = False
        for i in range(count):
            if seen[i] == bkey:
                dup = True
        if not dup:
            seen[count] = bkey
            count += 1
    return count


@njit(cache=True, parallel=True)
def _step_kernel(
    bounds, resume, status, cross, dx, dy, words, sig_h, sig_n, radius, alpha, log_ref,
    x, y, th, hc, hs, sc, q, r, logw, tok, root_keys, root_vals, root_n,
    node_child, node_owner, node_free, node_top, leaf_counts, leaf_owner, leaf_key, leaf_free, leaf_top,
    prior_keys, prior_rows, prior_counts, prior_tot, off_q, off_r,
    pose_xyt, pose_parent, pose_free, pose_top, cur, stats,
):  # fmt: skip
    """One filter step for every particle, in parallel over fixed chunks of particles.

    Per particle: heading random walk, its own step (1 + s) R(theta) z + noise, the exact edge
    crossings from its current hexagon, the eq. 18 weight from its counts before the step, then the
    symmetric count updates and the append of its new pose. Chunk c handles particles
    bounds[c]..bounds[c+1]-1 from resume[c]; it stops before a particle it cannot finish and says
    why in status[c]: 0 done, 1 its free stacks are too small, 2 the root is too full, 3 the
    crossing buffer is too small, 4 a count would overflow uint16 (fatal). The caller fixes that
    and calls again; particles done are not redone. Same inputs give the same result whatever the
    number of threads.

    Copy-on-write by ownership: a particle owns exactly the nodes and leaves stamped with its token;
    nobody else can reach them (tokens are renewed at resampling for every particle copied more
    than once), so it writes them in place, safely from parallel threads, and copies any other
    node or leaf before writing (every shared structure is read-only). Allocation pops from the
    chunk's own free stacks. The map accesses are written out in this one function on purpose:
    numba helper calls that take many arrays cost more (reference counting) than the work here.
    """
    n_chunks = bounds.shape[0] - 1
    half = root_keys.shape[1] // 2
    mask = root_keys.shape[1] - 1
    six_alpha = 6.0 * alpha
    has_prior = prior_keys.shape[0] > 1
    pmask = prior_keys.shape[0] - 1
    for c in prange(n_chunks):
        if status[c] != 0:
            cap = cross.shape[2] // 2  # crossings per step at most; the scratch takes 2 per crossing
            bq = cross[c, 0, :cap]
            br = cross[c, 1, :cap]
            bk = cross[c, 2, :cap]
            seen = cross[c, 3]
            stop = 0
            m = resume[c]
            while m < bounds[c + 1]:
                t = th[m] + sig_h * normal_from_word(words[0, m])
                cs = math.cos(t)
                sn = math.sin(t)
                f = 1.0 + sc[m]
                x0 = x[m]
                y0 = y[m]
                x1 = x0 + f * (cs * dx - sn * dy) + sig_n * normal_from_word(words[1, m])
                y1 = y0 + f * (sn * dx + cs * dy) + sig_n * normal_from_word(words[2, m])
                n, qe, re = hexgrid.crossings_kernel(q[m], r[m], x0, y0, x1, y1, radius, bq, br, bk)
                if n < 0:
                    stop = 3
                elif node_top[c] < 2 * n or leaf_top[c] < 2 * n:
                    stop = 1
                elif root_n[m] + 2 * n > half:
                    if root_n[m] + _new_blocks(m, bq, br, bk, n, off_q, off_r, root_keys, seen) > half:
                        stop = 2
                if stop != 0:
                    break
                # eq. 18 from the counts before this step
                prod = 1.0
                last_lkey = EMPTY_KEY
                leaf = -1
                for j in range(n):
                    hq = bq[j]
                    hr = br[j]
                    k = bk[j]
                    lkey = _key(hq >> LEAF_SHIFT, hr >> LEAF_SHIFT)
                    if lkey != last_lkey:
                        last_lkey = lkey
                        leaf = -1
                        bkey = _key(hq >> BLOCK_SHIFT, hr >> BLOCK_SHIFT)
                        s = _slot(bkey, mask)
                        while root_keys[m, s] != EMPTY_KEY:
                            if root_keys[m, s] == bkey:
                                leaf = node_child[root_vals[m, s], _child_index(hq, hr)]
                                break
                            s = (s + 1) & mask
                    cij = 0.0
                    ci = 0.0
                    if leaf >= 0:
                        o = _local_offset(hq, hr)
                        cij = leaf_counts[leaf, o + k]
                        ci = (
                            leaf_counts[leaf, o] + leaf_counts[leaf, o + 1] + leaf_counts[leaf, o + 2]
                            + leaf_counts[leaf, o + 3] + leaf_counts[leaf, o + 4] + leaf_counts[leaf, o + 5]
                        )  # fmt: skip
                    if has_prior:
                        hkey = _key(hq, hr)
                        s = _slot(hkey, pmask)
                        while prior_keys[s] != EMPTY_KEY:
                            if prior_keys[s] == hkey:
                                cij += prior_counts[prior_rows[s], k]
                                ci += prior_tot[prior_rows[s]]
                                break
                            s = (s + 1) & pmask
                    prod *= (cij + alpha) / (ci + six_alpha)
                # symmetric counts: edge k of (q, r) and edge k+3 of its neighbour
                tk = tok[m]
                for w in range(2 * n):
                    j = w >> 1
                    hq = bq[j]
                    hr = br[j]
                    k = bk[j]
                    if w & 1:
                        hq += off_q[k]
                        hr += off_r[k]
                        k = (k + 3) % 6
                    bkey = _key(hq >> BLOCK_SHIFT, hr >> BLOCK_SHIFT)
                    s = _slot(bkey, mask)
                    while root_keys[m, s] != EMPTY_KEY and root_keys[m, s] != bkey:
                        s = (s + 1) & mask
                    fresh = root_keys[m, s] == EMPTY_KEY
                    if fresh or node_owner[root_vals[m, s]] != tk:
                        node_top[c] -= 1
                        new = node_free[c, node_top[c]]
                        if fresh:
                            for i in range(NODE_CHILDREN):
                                node_child[new, i] = -1
                            root_keys[m, s] = bkey
                            root_n[m] += 1
                            stats[c, 0] += 1
                        else:
                            old = root_vals[m, s]
                            for i in range(NODE_CHILDREN):
                                node_child[new, i] = node_child[old, i]
                            stats[c, 1] += 1
                        node_owner[new] = tk
                        root_vals[m, s] = new
                    node = root_vals[m, s]
                    chi = _child_index(hq, hr)
                    leaf = node_child[node, chi]
                    if leaf < 0 or leaf_owner[leaf] != tk:
                        leaf_top[c] -= 1
                        new = leaf_free[c, leaf_top[c]]
                        if leaf < 0:
                            for i in range(LEAF_LEN):
                                leaf_counts[new, i] = 0
                            stats[c, 2] += 1
                        else:
                            for i in range(LEAF_LEN):
                                leaf_counts[new, i] = leaf_counts[leaf, i]
                            stats[c, 3] += 1
                        leaf_owner[new] = tk
                        leaf_key[new] = _key(hq >> LEAF_SHIFT, hr >> LEAF_SHIFT)
                        node_child[node, chi] = new
                        leaf = new
                    o = _local_offset(hq, hr) + k
                    if leaf_counts[leaf, o] == MAX_COUNT:
                        stop = 4
                        break
                    leaf_counts[leaf, o] += 1
                if stop != 0:
                    break
                x[m] = x1
                y[m] = y1
                th[m] = t
                hc[m] = cs
                hs[m] = sn
                q[m] = qe
                r[m] = re
                logw[m] += math.log(prod) + n * log_ref
                p = pose_free[pose_top - 1 - m]
                pose_xyt[p, 0] = x1
                pose_xyt[p, 1] = y1
                pose_xyt[p, 2] = t
                pose_parent[p] = cur[m]
                cur[m] = p
                m += 1
            resume[c] = m
            status[c] = stop


@njit(cache=True)
def _normalise_kernel(bounds, logw, x, y, hc, hs, w_out):
    """Normalised weights, ESS, weighted-mean position and circular-mean heading offset, best index,
    and log of the mean unnormalised weight (this epoch's factor of the marginal likelihood).

    Sequential (about 0.1 ms at 10 000 particles; as three parallel regions it took 0.5 ms, the
    cost of waking the worker threads), summed per chunk and the partial sums combined in chunk
    order. The best index is the first maximum.
    """
    n_chunks = bounds.shape[0] - 1
    cmax = np.empty(n_chunks)
    cbest = np.empty(n_chunks, np.int64)
    for c in range(n_chunks):
        top = -np.inf
        best = bounds[c]
        for m in range(bounds[c], bounds[c + 1]):
            if logw[m] > top:
                top = logw[m]
                best = m
        cmax[c] = top
        cbest[c] = best
    top = -np.inf
    best = 0
    for c in range(n_chunks):
        if cmax[c] > top:
            top = cmax[c]
            best = cbest[c]
    part = np.zeros((n_chunks, 6))
    for c in range(n_chunks):
        tot = 0.0
        sq = 0.0
        mx = 0.0
        my = 0.0
        ms = 0.0
        mc = 0.0
        for m in range(bounds[c], bounds[c + 1]):
            w = math.exp(logw[m] - top)
            w_out[m] = w
            tot += w
            sq += w * w
            mx += w * x[m]
            my += w * y[m]
            ms += w * hs[m]
            mc += w * hc[m]
        part[c, 0] = tot
        part[c, 1] = sq
        part[c, 2] = mx
        part[c, 3] = my
        part[c, 4] = ms
        part[c, 5] = mc
    sums = np.zeros(6)
    for c in range(n_chunks):
        for i in range(6):
            sums[i] += part[c, i]
    total = sums[0]
    for c in range(n_chunks):
        for m in range(bounds[c], bounds[c + 1]):
            w_out[m] /= total
    log_mean = top + math.log(total / logw.shape[0])
    mth = math.atan2(sums[4], sums[5])
    return total * total / sums[1], sums[2] / total, sums[3] / total, mth, best, log_mean


@njit(cache=True)
def _resample_kernel(anc, root_keys, root_vals, root_n, tok, next_token, cur, state_f, state_i):
    """In-place resampling of roots, tokens and path heads for ancestors that keep survivors in place.

    ``anc[m] == m`` for every surviving particle (``resampling.survivors_in_place``), so only the
    slots of dropped particles are overwritten with a copy of their ancestor's root (the sources
    are survivors, never overwritten). A particle that is its ancestor's only copy keeps the token
    (it still owns that lineage's patches); all copies of an ancestor drawn twice or more get fresh
    tokens, so each of them copies a patch before writing to it. The per-particle state rows
    (``state_f``, ``state_i``: (k, n) float and integer) are resampled in place alike. Returns the
    next free token.
    """
    n_part, cap = root_keys.shape
    offspring = np.zeros(n_part, np.int64)
    for m in range(n_part):
        offspring[anc[m]] += 1
    for m in range(n_part):
        a = anc[m]
        if a != m:
            root_n[m] = root_n[a]
            for s in range(cap):
                root_keys[m, s] = root_keys[a, s]
                root_vals[m, s] = root_vals[a, s]
            cur[m] = cur[a]
            for i in range(state_f.shape[0]):
                state_f[i, m] = state_f[i, a]
            for i in range(state_i.shape[0]):
                state_i[i, m] = state_i[i, a]
        if offspring[a] > 1:
            tok[m] = next_token
            next_token += 1
    return next_token


@njit(cache=True)
def _mark_kernel(root_keys, root_vals, node_child, node_live, leaf_live):
    """Mark the nodes and leaves reachable from any particle's root (the rest is garbage)."""
    node_live[:] = False
    leaf_live[:] = False
    n_part, cap = root_keys.shape
    for m in range(n_part):
        for s in range(cap):
            if root_keys[m, s] != EMPTY_KEY:
                nd = root_vals[m, s]
                if not node_live[nd]:
                    node_live[nd] = True
                    for c in range(NODE_CHILDREN):
                        leaf = node_child[nd, c]
                        if leaf >= 0:
                            leaf_live[leaf] = True


@njit(cache=True)
def _mark_poses_kernel(cur, pose_parent, live):
    """Mark every pose on some particle's path back to the start; returns how many are live."""
    n_live = 0
    for m in range(cur.shape[0]):
        p = cur[m]
        while p >= 0 and not live[p]:
            live[p] = True
            n_live += 1
            p = pose_parent[p]
    return n_live


@njit(cache=True)
def _rehash_kernel(root_keys, root_vals, new_keys, new_vals):
    n_part, cap = root_keys.shape
    mask = new_keys.shape[1] - 1
    for m in range(n_part):
        for s in range(cap):
            k = root_keys[m, s]
            if k != EMPTY_KEY:
                t = _slot(k, mask)
                while new_keys[m, t] != EMPTY_KEY:
                    t = (t + 1) & mask
                new_keys[m, t] = k
                new_vals[m, t] = root_vals[m, s]


# -- numba kernels: accumulated and particle maps -------------------------------------------------------
@njit(cache=True)
def _accumulate_kernel(W, root_keys, root_vals, node_child, leaf_key, leaf_counts, node_w, leaf_w):
    """Eq. 9 by patch, first part: patch keys (P,) and their live leaves grouped (order, weights, start).

    The accumulated counts of patch g are the sum over order[start[g]:start[g+1]] of weight x
    counts (:func:`_sum_patches_kernel`).

    The weight of a node is the sum of the weights of the particles whose root names it, the weight
    of a leaf the sum over the nodes naming it. Only what the roots reach is visited (cost: roots +
    reached nodes + live leaves, never particles x map nor the whole pools); ``node_w`` and
    ``leaf_w`` are zeroed scratch arrays of the pools' sizes, left zeroed. Sums run in the order
    things are first reached from particle 0 on (deterministic).
    """
    n_part, cap = root_keys.shape
    nodes = np.empty(n_part * cap, np.int64)
    n_nodes = 0
    for m in range(n_part):
        w = W[m]
        if w > 0.0:
            for s in range(cap):
                if root_keys[m, s] != EMPTY_KEY:
                    nd = root_vals[m, s]
                    if node_w[nd] == 0.0:
                        nodes[n_nodes] = nd
                        n_nodes += 1
                    node_w[nd] += w
    live = np.empty(n_nodes * NODE_CHILDREN, np.int64)
    n_live = 0
    for i in range(n_nodes):
        nd = nodes[i]
        w = node_w[nd]
        for c in range(NODE_CHILDREN):
            leaf = node_child[nd, c]
            if leaf >= 0:
                if leaf_w[leaf] == 0.0:
                    live[n_live] = leaf
                    n_live += 1
                leaf_w[leaf] += w
    tcap = 16
    while tcap < 2 * n_live:
        tcap *= 2
    tmask = tcap - 1
    table = np.full(tcap, EMPTY_KEY, np.int64)
    trow = np.empty(tcap, np.int64)
    row_of = np.empty(n_live, np.int64)
    keys = np.empty(n_live, np.int64)
    n_rows = 0
    for i in range(n_live):
        key = leaf_key[live[i]]
        s = _slot(key, tmask)
        while table[s] != EMPTY_KEY and table[s] != key:
            s = (s + 1) & tmask
        if table[s] == EMPTY_KEY:
            table[s] = key
            trow[s] = n_rows
            keys[n_rows] = key
            n_rows += 1
        row_of[i] = trow[s]
    # leaves grouped by patch (counting sort, first-reached order kept within a patch)
    start = np.zeros(n_rows + 1, np.int64)
    for i in range(n_live):
        start[row_of[i] + 1] += 1
    for g in range(n_rows):
        start[g + 1] += start[g]
    fill = start[:-1].copy()
    order = np.empty(n_live, np.int64)
    order_w = np.empty(n_live)
    for i in range(n_live):
        g = row_of[i]
        order[fill[g]] = live[i]
        order_w[fill[g]] = leaf_w[live[i]]
        fill[g] += 1
    for i in range(n_nodes):
        node_w[nodes[i]] = 0.0
    for i in range(n_live):
        leaf_w[live[i]] = 0.0
    return keys[:n_rows].copy(), order, order_w, start


@njit(cache=True, parallel=True)
def _sum_patches_kernel(order, order_w, start, leaf_counts):
    """Per patch g, the sum of weight x counts over its leaves order[start[g]:start[g+1]] (in order).

    Called from Python, not from another jitted function: a cached jitted caller of a parallel
    function crashes when loaded from numba's cache.
    """
    n_rows = start.shape[0] - 1
    out = np.zeros((n_rows, LEAF_LEN))
    for g in prange(n_rows):
        for i in range(start[g], start[g + 1]):
            leaf = order[i]
            w = order_w[i]
            for j in range(LEAF_LEN):
                out[g, j] += w * leaf_counts[leaf, j]
    return out


def _patches_to_map(patch_keys, patch_counts, start_qr, radius, alpha) -> TransitionMap:
    """Hexagons with a positive count (plus the start hexagon) of patches (P, 384) keyed by coordinate."""
    pq = np.floor_divide(patch_keys + np.int64(2**31), _KEY_SCALE)
    pr = patch_keys - pq * _KEY_SCALE
    counts = np.asarray(patch_counts, np.float64).reshape(-1, LEAF_HEXES, 6)
    pi, li = np.nonzero(counts.sum(axis=2) > 0)
    q = pq[pi] * LEAF_SIDE + li // LEAF_SIDE
    r = pr[pi] * LEAF_SIDE + li % LEAF_SIDE
    tmap = TransitionMap.from_arrays(np.stack([q, r], axis=1), counts[pi, li], radius, alpha)
    return tmap.with_hexes(np.array([start_qr], np.int64))


# -- the filter ---------------------------------------------------------------------------------------------
def _walk_steps(walk_or_steps) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float]]:
    """Measured steps (n, 2) in the filter frame, measured pose headings (n+1,), start pose."""
    if hasattr(walk_or_steps, "dx_m") and hasattr(walk_or_steps, "dy_m"):
        w = walk_or_steps
        h0 = float(getattr(w, "start_heading_rad", 0.0))
        c, s = math.cos(h0), math.sin(h0)
        dx = np.asarray(w.dx_m, np.float64)
        dy = np.asarray(w.dy_m, np.float64)
        steps = np.stack([c * dx - s * dy, s * dx + c * dy], axis=1)
        start = (float(getattr(w, "start_x_m", 0.0)), float(getattr(w, "start_y_m", 0.0)), h0)
    else:
        steps = np.asarray(walk_or_steps, np.float64)
        if steps.ndim != 2 or steps.shape[1] != 2:
            raise ValueError(f"steps must be an (n, 2) array of dx_m, dy_m, got shape {steps.shape}")
        start = (0.0, 0.0, 0.0)
    if len(steps) == 0:
        raise ValueError("the walk has no steps")
    if not np.all(np.isfinite(steps)):
        raise ValueError("steps must be finite")
    length = np.hypot(steps[:, 0], steps[:, 1])
    heading = np.arctan2(steps[:, 1], steps[:, 0])
    # A zero-length step keeps the previous heading (the start heading at first).
    idx = np.where(length > 0, np.arange(len(steps)), -1)
    idx = np.maximum.accumulate(idx)
    headings = np.concatenate([[start[2]], np.where(idx >= 0, heading[np.maximum(idx, 0)], start[2])])
    return steps, headings, start


def _wrap_rad(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


class FootSlam:
    """The FootSLAM filter as an iterator: each ``next()`` runs one step and returns a :class:`StepStatus`.

    ``FootSlam(walk_or_steps, params, seed, prior_map=None, prior_weight=1.0)``: a ``Walk`` (or an
    (n, 2) array of measured steps dx_m, dy_m starting at (0, 0, 0)), :class:`FootSlamParams`, an
    integer seed (or a ``numpy.random.Generator``), an optional prior map (Turbo FeetSLAM, same
    hexagon radius) whose counts times ``prior_weight`` are added in eq. 18. Stop iterating at any
    step to cancel; :meth:`result` gives the outputs up to the steps done so far.
    """

    def __init__(self, walk_or_steps, params: FootSlamParams | None = None, seed=0, prior_map=None,
                 prior_weight: float = 1.0):  # fmt: skip
        self.params = params = params if params is not None else FootSlamParams()
        if not isinstance(params, FootSlamParams):
            raise TypeError("params must be a FootSlamParams")
        self._steps, self._headings, start = _walk_steps(walk_or_steps)
        self.n_steps = len(self._steps)
        bad = [s for s in params.snapshot_steps if s > self.n_steps]
        if bad:
            raise ValueError(f"snapshot_steps {bad[0]} is beyond the walk's {self.n_steps} steps")
        self._rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        n = params.n_particles
        self._radius = float(params.hex_radius_m)
        self._alpha = float(params.alpha)
        self._log_ref = -math.log(params.crossing_reference_prob)
        self._setup_prior(prior_map, prior_weight)

        # particle state (struct of arrays): float rows x, y, heading offset and its cos and sin, scale
        # error; integer rows q, r (the current hexagon). Resampling gathers the rows in place.
        self._sf = np.empty((6, n))
        self._si = np.empty((2, n), np.int64)
        self._x, self._y, self._th, self._hc, self._hs, self._sc = self._sf
        self._q, self._r = self._si
        self._x[:] = start[0]
        self._y[:] = start[1]
        q0, r0 = hexgrid.point_to_hex(start[0], start[1], self._radius)
        self._start_qr = (int(q0), int(r0))
        if params.initial_position_sigma_m > 0:
            self._x += params.initial_position_sigma_m * self._rng.standard_normal(n)
            self._y += params.initial_position_sigma_m * self._rng.standard_normal(n)
        q, r = hexgrid.point_to_hex(self._x, self._y, self._radius)
        self._q[:] = q
        self._r[:] = r
        self._th[:] = params.initial_heading_sigma_rad * self._rng.standard_normal(n)
        self._hc[:] = np.cos(self._th)
        self._hs[:] = np.sin(self._th)
        self._sc[:] = params.scale_sigma_frac * self._rng.standard_normal(n)
        self._logw = np.zeros(n)
        self._W = np.full(n, 1.0 / n)
        self._log_evidence = self._log_mean = 0.0
        self._tok = np.arange(n, dtype=np.int64)
        self._next_token = n
        longest = float(np.max(np.hypot(self._steps[:, 0], self._steps[:, 1])))
        self._cap = hexgrid.max_crossings(longest * 1.5 + 1.0, self._radius)

        # chunks of the parallel step
        n_chunks = int(min(MAX_CHUNKS, max(1, -(-n // CHUNK_PARTICLES))))
        self._bounds = np.linspace(0, n, n_chunks + 1).round().astype(np.int64)
        self._resume = np.zeros(n_chunks, np.int64)
        self._status = np.zeros(n_chunks, np.int64)
        self._stats = np.zeros((n_chunks, 4), np.int64)  # node new, node copy, leaf new, leaf copy
        # per-chunk buffers (crossings q, r, edge and a scratch): allocated here, not per particle in
        # the kernel (an allocation per particle-step cost ~0.1 us, and 3x the time with tracemalloc on)
        self._cross = np.empty((n_chunks, 4, 2 * self._cap), np.int64)

        # map pools: per-particle roots, global nodes and leaves with per-chunk free stacks
        self._root_keys = np.full((n, 16), EMPTY_KEY, np.int64)
        self._root_vals = np.full((n, 16), -1, np.int32)
        self._root_n = np.zeros(n, np.int64)
        self._reserved: dict[str, np.ndarray] = {}
        self._node_child = np.empty((0, NODE_CHILDREN), np.int32)
        self._node_owner = np.empty(0, np.int64)
        self._leaf_counts = np.empty((0, LEAF_LEN), np.uint16)
        self._leaf_owner = np.empty(0, np.int64)
        self._leaf_key = np.empty(0, np.int64)
        self._n_collections = 0
        self._node_w = np.zeros(0)  # scratch of the accumulated map, zero between uses
        self._leaf_w = np.zeros(0)
        self._live = (0, 0)
        self._collect(nodes_wanted=max(256, 8 * n), leaves_wanted=max(1024, 8 * n))  # grows as needed
        # pose tree (reference counted): one shared start pose
        self._pose_xyt = np.empty((0, 3))  # x_m, y_m, heading offset_rad
        self._pose_parent = np.empty(0, np.int32)
        self._pose_free = np.empty(0, np.int32)
        self._pose_top = 0
        self._n_pose_collections = 0
        self._grow_poses(8 * n + 16)
        if params.initial_position_sigma_m > 0 or params.initial_heading_sigma_rad > 0:
            # each particle its own start pose (x, y, initial heading offset)
            self._pose_top -= n
            self._cur = self._pose_free[self._pose_top : self._pose_top + n].astype(np.int32)
            self._pose_xyt[self._cur] = np.stack([self._x, self._y, self._th], axis=1)
            self._pose_parent[self._cur] = -1
        else:
            self._pose_top -= 1
            p0 = self._pose_free[self._pose_top]
            self._pose_xyt[p0] = (start[0], start[1], 0.0)
            self._pose_parent[p0] = -1
            self._cur = np.full(n, p0, np.int32)

        # outputs so far
        self.steps_done = 0
        self._ess = np.empty(self.n_steps)
        self._mean = np.empty((self.n_steps + 1, 3))
        self._mean[0] = start
        self._resampled: list[int] = []
        self._series: list[tuple] = []
        self._snapshots: dict[int, TransitionMap] = {}
        self._best = 0
        self._timings = {"step": 0.0, "resample": 0.0, "metrics": 0.0, "collect": 0.0}
        self._observe(0)

    # -- pools --------------------------------------------------------------------------------------
    def _setup_prior(self, prior_map, prior_weight) -> None:
        w = prior_weight
        if isinstance(w, bool) or not isinstance(w, int | float | np.integer | np.floating):
            raise ValueError(f"prior_weight must be a number, got {prior_weight!r}")
        w = float(w)
        if not math.isfinite(w) or w < 0:
            raise ValueError(f"prior_weight must be a finite number >= 0, got {prior_weight!r}")
        if prior_map is None or w == 0 or prior_map.n_hexes == 0:
            self._prior_keys = np.full(1, EMPTY_KEY, np.int64)
            self._prior_rows = np.zeros(1, np.int32)
            self._prior_counts = np.zeros((1, 6))
            self._prior_tot = np.zeros(1)
            return
        if not isinstance(prior_map, TransitionMap):
            raise TypeError("prior_map must be a TransitionMap")
        if prior_map.hex_radius_m != self._radius:
            raise MapMismatchError(
                f"prior map hexagon radius {prior_map.hex_radius_m} m differs from the filter's "
                f"{self._radius} m"
            )
        counts = prior_map.counts * float(w)
        cap = 1 << max(2, int(np.ceil(np.log2(2 * prior_map.n_hexes + 1))))
        self._prior_keys, self._prior_rows = _build_hash(prior_map.keys, cap)
        self._prior_counts = np.ascontiguousarray(counts)
        self._prior_tot = counts.sum(axis=1)

    def _collect(self, nodes_wanted: int = 0, leaves_wanted: int = 0) -> None:
        """Mark-and-sweep of nodes and leaves; grow a pool whose free part is under half; refill stacks.

        Free indices are dealt to the chunks in contiguous, equal shares (deterministic).
        """
        node_live = np.zeros(len(self._node_owner), np.bool_)
        leaf_live = np.zeros(len(self._leaf_owner), np.bool_)
        _mark_kernel(self._root_keys, self._root_vals, self._node_child, node_live, leaf_live)
        n_chunks = len(self._bounds) - 1
        floor = n_chunks * (8 * self._cap + 16)  # every chunk can always finish one particle
        live_nodes, live_leaves = int(node_live.sum()), int(leaf_live.sum())
        self._live = (live_nodes, live_leaves)
        want_nodes = max(nodes_wanted, 4 * live_nodes + floor)
        if len(node_live) < want_nodes:
            size = max(want_nodes, 2 * len(node_live))
            self._grow("_node_child", size)
            self._grow("_node_owner", size)
            node_live = np.concatenate([node_live, np.zeros(size - len(node_live), np.bool_)])
        want_leaves = max(leaves_wanted, 2 * live_leaves + floor)
        if len(leaf_live) < want_leaves:
            size = max(want_leaves, 2 * len(leaf_live))
            self._grow("_leaf_counts", size)
            self._grow("_leaf_owner", size)
            self._grow("_leaf_key", size)
            leaf_live = np.concatenate([leaf_live, np.zeros(size - len(leaf_live), np.bool_)])
        self._node_free, self._node_top = _deal(np.flatnonzero(~node_live), n_chunks)
        self._leaf_free, self._leaf_top = _deal(np.flatnonzero(~leaf_live), n_chunks)
        self._n_collections += 1

    def _collect_poses(self) -> None:
        """Mark the poses on the particles' paths, free the rest; grow the pool when over half is live."""
        live = np.zeros(len(self._pose_parent), np.bool_)
        n_live = _mark_poses_kernel(self._cur, self._pose_parent, live)
        free = np.flatnonzero(~live).astype(np.int32)
        self._pose_free[: len(free)] = free[::-1]  # lowest index popped first
        self._pose_top = len(free)
        self._n_pose_collections += 1
        n = self.params.n_particles
        if len(free) < max(n, n_live):
            self._grow_poses(max(n, 2 * n_live + n - len(free)))

    def _grow_poses(self, extra: int) -> None:
        old = len(self._pose_parent)
        for name in ("_pose_xyt", "_pose_parent"):
            self._grow(name, old + extra)
        free = np.empty(old + extra, np.int32)
        free[:extra] = np.arange(old + extra - 1, old - 1, -1, dtype=np.int32)
        free[extra : extra + self._pose_top] = self._pose_free[: self._pose_top]
        self._pose_free = free
        self._pose_top += extra

    def _grow(self, name: str, n: int) -> None:
        """Give pool array ``name`` n rows, keeping its rows. A pool is a prefix of a reservation of 4x
        the rows asked for in anonymous memory whose pages cost nothing until written, so growing
        mostly copies nothing (and the pools get no transparent huge pages: faulting those in stalled
        for about 4 ms per MiB on the benchmark machine, 0.2-0.4 s per growth)."""
        arr = getattr(self, name)
        full = self._reserved.get(name)
        if full is None or len(full) < n:
            full = _reserve(4 * n, arr.shape[1:], arr.dtype)
            full[: len(arr)] = arr
            self._reserved[name] = full
        setattr(self, name, full[:n])

    def _grow_roots(self) -> None:
        n, cap = self._root_keys.shape
        keys = np.full((n, 2 * cap), EMPTY_KEY, np.int64)
        vals = np.full((n, 2 * cap), -1, np.int32)
        _rehash_kernel(self._root_keys, self._root_vals, keys, vals)
        self._root_keys, self._root_vals = keys, vals

    # -- stepping -------------------------------------------------------------------------------------
    def __iter__(self) -> Iterator[StepStatus]:
        return self

    def __next__(self) -> StepStatus:
        if self.steps_done >= self.n_steps:
            raise StopIteration
        return self.step()

    def step(self) -> StepStatus:
        """Run the next step of the walk (propagate, weight, count, maybe resample)."""
        if self.steps_done >= self.n_steps:
            raise RuntimeError("the walk is finished")
        p = self.params
        n = p.n_particles
        k = self.steps_done
        dx, dy = self._steps[k]
        t0 = time.perf_counter()
        # three N(0, 1) per particle (heading walk, step noise x, y): raw words of the seeded generator,
        # made normal in the parallel kernel (app/engine/normal.py)
        words = self._rng.bit_generator.random_raw(3 * n).reshape(3, n)
        if self._pose_top < n:
            self._collect_poses()
        self._resume[:] = self._bounds[:-1]
        self._status[:] = -1
        while True:
            with numba.parallel_chunksize(2):  # dynamic: a descheduled thread holds 2 chunks only
                _step_kernel(
                    self._bounds, self._resume, self._status, self._cross, dx, dy, words,
                    p.heading_rw_sigma_rad, p.step_noise_sigma_m, self._radius, self._alpha, self._log_ref,
                    self._x, self._y, self._th, self._hc, self._hs, self._sc, self._q, self._r,
                    self._logw, self._tok,
                    self._root_keys, self._root_vals, self._root_n,
                    self._node_child, self._node_owner, self._node_free, self._node_top,
                    self._leaf_counts, self._leaf_owner, self._leaf_key, self._leaf_free, self._leaf_top,
                    self._prior_keys, self._prior_rows, self._prior_counts, self._prior_tot,
                    hexgrid._OFF_Q, hexgrid._OFF_R,
                    self._pose_xyt, self._pose_parent,
                    self._pose_free, self._pose_top, self._cur, self._stats,
                )  # fmt: skip
            if not self._status.any():
                break
            if np.any(self._status == 4):
                raise OverflowError(
                    f"a particle crossed one hexagon edge more than {MAX_COUNT} times (counts are uint16); "
                    "this filter cannot continue"
                )
            if np.any(self._status == 3):
                self._cap *= 2  # a step crossed more edges than the buffer holds
                self._cross = np.empty((len(self._bounds) - 1, 4, 2 * self._cap), np.int64)
            if np.any(self._status == 2):
                self._grow_roots()
            if np.any(self._status == 1):
                tc = time.perf_counter()
                self._collect()
                self._timings["collect"] += time.perf_counter() - tc
            self._status[self._status != 0] = -1
        self._pose_top -= n
        ess, mx, my, mth, best, self._log_mean = _normalise_kernel(
            self._bounds, self._logw, self._x, self._y, self._hc, self._hs, self._W
        )
        self._best = int(best)
        self._ess[k] = ess
        self._mean[k + 1] = (mx, my, _wrap_rad(self._headings[k + 1] + mth))
        self.steps_done = k + 1
        t1 = time.perf_counter()
        self._observe(k + 1)
        t2 = time.perf_counter()
        resampled = ess < p.ess_threshold_frac * n
        if resampled:
            self._resample()
        t3 = time.perf_counter()
        self._timings["step"] += t1 - t0
        self._timings["metrics"] += t2 - t1
        self._timings["resample"] += t3 - t2
        return StepStatus(k + 1, self.n_steps, float(ess), bool(resampled))

    @property
    def log_evidence_nats(self) -> float:
        """Log marginal likelihood estimate of the steps done so far (see :class:`FootSlamResult`)."""
        return self._log_evidence + self._log_mean

    def _resample(self) -> None:
        drawn = rs.resample(self.params.resampling, self._W, self.params.n_particles, self._rng)
        anc = rs.survivors_in_place(drawn)
        self._next_token = _resample_kernel(
            anc, self._root_keys, self._root_vals, self._root_n, self._tok, self._next_token,
            self._cur, self._sf, self._si,
        )  # fmt: skip
        self._log_evidence += self._log_mean  # the epoch's factor, before the weights are reset
        self._log_mean = 0.0
        self._logw[:] = 0.0
        self._W[:] = 1.0 / self.params.n_particles
        # The best particle survives in its own slot (W_best >= 1/n gives it a copy with systematic
        # resampling); with another scheme it may not, then the most copied one stands in.
        if anc[self._best] != self._best:
            self._best = int(np.argmax(np.bincount(anc, minlength=len(anc))))
        self._resampled.append(self.steps_done)

    def _observe(self, k: int) -> None:
        """Entropy series point and snapshot at step k, if due."""
        p = self.params
        want_series = k % p.entropy_stride_steps == 0 or k == self.n_steps
        want_snap = k in p.snapshot_steps
        if not (want_series or want_snap):
            return
        acc = self.accumulated_map()
        if want_series:
            self._series.append(_series_row(k, acc))
        if want_snap:
            self._snapshots[k] = acc

    # -- maps and paths ---------------------------------------------------------------------------------
    def accumulated_map(self, weights: np.ndarray | None = None) -> TransitionMap:
        """The accumulated posterior map (eq. 9) with the current normalised weights (or given ones)."""
        W = self._W if weights is None else np.asarray(weights, np.float64)
        if len(self._node_w) != len(self._node_owner) or len(self._leaf_w) != len(self._leaf_owner):
            self._node_w = np.zeros(len(self._node_owner))
            self._leaf_w = np.zeros(len(self._leaf_owner))
        keys, order, order_w, start = _accumulate_kernel(
            W, self._root_keys, self._root_vals, self._node_child, self._leaf_key, self._leaf_counts,
            self._node_w, self._leaf_w,
        )  # fmt: skip
        with numba.parallel_chunksize(1):
            sums = _sum_patches_kernel(order, order_w, start, self._leaf_counts)
        return _patches_to_map(keys, sums, self._start_qr, self._radius, self._alpha)

    def particle_map(self, m: int) -> TransitionMap:
        """The transition map of particle m (integer counts as float64), with the start hexagon."""
        leaves = []
        for s in range(self._root_keys.shape[1]):
            if self._root_keys[m, s] != EMPTY_KEY:
                children = self._node_child[self._root_vals[m, s]]
                leaves.extend(int(c) for c in children if c >= 0)
        leaves = np.array(sorted(leaves, key=lambda c: self._leaf_key[c]), np.int64)
        keys = self._leaf_key[leaves]
        return _patches_to_map(keys, self._leaf_counts[leaves], self._start_qr, self._radius, self._alpha)

    def particle_path(self, m: int) -> np.ndarray:
        """Poses (steps_done + 1, 3) x_m, y_m, heading_rad of particle m, from the start."""
        out = np.empty((self.steps_done + 1, 3))
        p = int(self._cur[m])
        i = self.steps_done
        while p >= 0:
            out[i] = self._pose_xyt[p]
            p = int(self._pose_parent[p])
            i -= 1
        out[:, 2] = _wrap_rad(out[:, 2] + self._headings[: self.steps_done + 1])
        return out

    @property
    def best_particle(self) -> int:
        """Index of the particle with the highest current weight."""
        return self._best

    def pool_stats(self) -> dict[str, int]:
        """Sizes of the pools, live patches (as of the last collection) and copy-on-write counters."""
        st = self._stats.sum(axis=0)
        return {
            "leaves_allocated": len(self._leaf_owner),
            "nodes_allocated": len(self._node_owner),
            "leaves_live_at_last_collection": self._live[1],
            "nodes_live_at_last_collection": self._live[0],
            "collections": self._n_collections,
            "poses_allocated": len(self._pose_parent),
            "pose_collections": self._n_pose_collections,
            "root_capacity": int(self._root_keys.shape[1]),
            "nodes_created": int(st[0]),
            "nodes_copied": int(st[1]),
            "leaves_created": int(st[2]),
            "leaves_copied": int(st[3]),
            "pool_bytes": int(
                self._leaf_counts.nbytes + self._leaf_owner.nbytes + self._leaf_key.nbytes
                + self._node_child.nbytes + self._node_owner.nbytes + self._root_keys.nbytes
                + self._root_vals.nbytes + self._pose_xyt.nbytes + self._pose_parent.nbytes
            ),
        }  # fmt: skip

    def result(self) -> FootSlamResult:
        """Outputs after the steps done so far (eq. 9 map with the current weights, best particle...)."""
        k = self.steps_done
        acc = self.accumulated_map()
        series = np.array(self._series, dtype=ENTROPY_SERIES_DTYPE)
        if series["step"][-1] != k:  # stopped early: close the series at the last step done
            series = np.concatenate([series, np.array([_series_row(k, acc)], dtype=ENTROPY_SERIES_DTYPE)])
        best = self._best
        return FootSlamResult(
            accumulated_map=acc,
            best_map=self.particle_map(best),
            best_path=self.particle_path(best),
            mean_path=self._mean[: k + 1].copy(),
            entropy_series=series,
            snapshots=dict(self._snapshots),
            ess=self._ess[:k].copy(),
            weights=self._W.copy(),
            best_particle=best,
            steps_done=k,
            n_steps=self.n_steps,
            resample_steps=np.array(self._resampled, np.int64),
            log_evidence_nats=self.log_evidence_nats,
            best_scale_error_frac=float(self._sc[best]),
            timings_s=dict(self._timings),
        )


def _series_row(k: int, acc: TransitionMap) -> tuple:
    """(step, map entropy eq. 26, step entropy rate eq. 32, hexagons) of the accumulated map, in bits."""
    h = entropy.map_entropy_from_counts(acc.counts, acc.alpha, "bits")
    rate = entropy.step_entropy_rate_from_counts(acc.counts, acc.alpha, "bits")
    return (k, float(h), float(rate), acc.n_hexes)


def _deal(free: np.ndarray, n_chunks: int) -> tuple[np.ndarray, np.ndarray]:
    """Deal free indices round-robin to n_chunks equal stacks, lowest on top (a few left over until the
    next sweep): every chunk reuses the lowest free rows first, so the rows in use stay few and warm
    in the cache and the pools' untouched tails are never paged in."""
    per = len(free) // (n_chunks * DEAL_RUN) * DEAL_RUN
    runs = free[: per * n_chunks].reshape(per // DEAL_RUN, n_chunks, DEAL_RUN).transpose(1, 0, 2)
    stacks = np.ascontiguousarray(runs.reshape(n_chunks, per)[:, ::-1], dtype=np.int32)
    return stacks, np.full(n_chunks, per, np.int64)


def _reserve(n: int, row_shape: tuple, dtype) -> np.ndarray:
    """An (n, *row_shape) array of fresh anonymous memory (zeros; a page is only backed once written)."""
    dtype = np.dtype(dtype)
    buf = mmap.mmap(-1, max(1, n * math.prod(row_shape) * dtype.itemsize))
    return np.frombuffer(buf, dtype, count=n * math.prod(row_shape)).reshape(n, *row_shape)


def _build_hash(keys: np.ndarray, cap: int) -> tuple[np.ndarray, np.ndarray]:
    table = np.full(cap, EMPTY_KEY, np.int64)
    rows = np.zeros(cap, np.int32)
    _fill_hash(np.asarray(keys, np.int64), table, rows)
    return table, rows


@njit(cache=True)
def _fill_hash(keys, table, rows):
    mask = table.shape[0] - 1
    for i in range(keys.shape[0]):
        s = _slot(keys[i], mask)
        while table[s] != EMPTY_KEY:
            s = (s + 1) & mask
        table[s] = keys[i]
        rows[s] = i


def run_footslam(walk_or_steps, params: FootSlamParams | None = None, seed=0, prior_map=None,
                 prior_weight: float = 1.0, progress=None) -> FootSlamResult:  # fmt: skip
    """Run the whole walk and return the result; ``progress(status)`` is called after every step."""
    fs = FootSlam(walk_or_steps, params, seed, prior_map, prior_weight)
    for status in fs:
        if progress is not None:
            progress(status)
    return fs.result()


__all__ = [
    "ENTROPY_SERIES_DTYPE",
    "FootSlam",
    "FootSlamParams",
    "FootSlamResult",
    "StepStatus",
    "run_footslam",
]
