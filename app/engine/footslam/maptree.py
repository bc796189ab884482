"""The copy-on-write map pool of the FootSLAM particles (gmapping's ``harray2d`` as a three-level
persistent tree) and its numba kernels: keys, hashing, marking, rehashing, the accumulated map.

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

Accumulated map (eq. 9) without touching particles x map: the weight of a node is the sum of the
normalised weights of the particles whose root names it, the weight of a leaf the sum over the
nodes naming it, and the accumulated counts the sum over live leaves of weight x counts, grouped by
patch coordinate. Its hexagons are those with positive accumulated counts plus the start hexagon
(the hexagons visited up to that step, Figs. 9-10).

The ``inline="always"`` helpers here are also used by the step kernel (:mod:`.kernels`).
"""

from __future__ import annotations

import math
import mmap

import numpy as np
from numba import njit, prange

from app.engine.transition_map import TransitionMap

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
DEAL_RUN = 64  #: free rows are dealt to the chunks in runs of this many (no two threads write one cache line)


# -- numba kernels: hashing and lookups -------------------------------------------------------------
@njit(cache=True, inline="always")
def pack_key(a, b):
    """One int64 key of two coordinates (a block's, a patch's or a hexagon's)."""
    return a * _KEY_SCALE + b


@njit(cache=True, inline="always")
def hash_slot(key, mask):
    """Slot of ``key`` in an open-addressing table of ``mask + 1`` slots (Fibonacci hashing)."""
    h = key * _HASH_MUL
    h ^= h >> 29
    return h & mask


@njit(cache=True, inline="always")
def child_index(q, r):
    return ((q >> LEAF_SHIFT) & (NODE_SIDE - 1)) * NODE_SIDE + ((r >> LEAF_SHIFT) & (NODE_SIDE - 1))


@njit(cache=True, inline="always")
def local_offset(q, r):
    return (((q & (LEAF_SIDE - 1)) * LEAF_SIDE) + (r & (LEAF_SIDE - 1))) * 6


@njit(cache=True, inline="always")
def root_slot(root_keys, m, bkey):
    """Slot of block ``bkey`` in particle m's root, or -(free slot) - 1 where it would be inserted."""
    mask = root_keys.shape[1] - 1
    s = hash_slot(bkey, mask)
    while True:
        k = root_keys[m, s]
        if k == bkey:
            return s
        if k == EMPTY_KEY:
            return -s - 1
        s = (s + 1) & mask


@njit(cache=True, inline="always")
def new_blocks(m, bq, br, bk, n, off_q, off_r, root_keys, seen):
    """Number of distinct blocks the 2n count writes of this step would add to particle m's root
    (``seen``: scratch of at least 2n entries)."""
    count = 0
    for j in range(2 * n):
        hq = bq[j // 2]
        hr = br[j // 2]
        if j % 2 == 1:
            hq += off_q[bk[j // 2]]
            hr += off_r[bk[j // 2]]
        bkey = pack_key(hq >> BLOCK_SHIFT, hr >> BLOCK_SHIFT)
        if root_slot(root_keys, m, bkey) >= 0:
            continue
        dup = False
        for i in range(count):
            if seen[i] == bkey:
                dup = True
        if not dup:
            seen[count] = bkey
            count += 1
    return count


@njit(cache=True)
def mark_kernel(root_keys, root_vals, node_child, node_live, leaf_live):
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
def mark_poses_kernel(cur, pose_parent, live):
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
def rehash_kernel(root_keys, root_vals, new_keys, new_vals):
    """Every root re-inserted into the (larger) empty tables ``new_keys``, ``new_vals`` (roots grow)."""
    n_part, cap = root_keys.shape
    mask = new_keys.shape[1] - 1
    for m in range(n_part):
        for s in range(cap):
            k = root_keys[m, s]
            if k != EMPTY_KEY:
                t = hash_slot(k, mask)
                while new_keys[m, t] != EMPTY_KEY:
                    t = (t + 1) & mask
                new_keys[m, t] = k
                new_vals[m, t] = root_vals[m, s]


# -- numba kernels: accumulated and particle maps -------------------------------------------------------
@njit(cache=True)
def accumulate_kernel(W, root_keys, root_vals, node_child, leaf_key, leaf_counts, node_w, leaf_w):
    """Eq. 9 by patch, first part: patch keys (P,) and their live leaves grouped (order, weights, start).

    The accumulated counts of patch g are the sum over order[start[g]:start[g+1]] of weight x
    counts (:func:`sum_patches_kernel`).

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
        s = hash_slot(key, tmask)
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
def sum_patches_kernel(order, order_w, start, leaf_counts):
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


def patches_to_map(patch_keys, patch_counts, start_qr, radius, alpha) -> TransitionMap:
    """Hexagons with a positive count (plus the start hexagon) of patches (P, 384) keyed by coordinate."""
    pq = np.floor_divide(patch_keys + np.int64(2**31), _KEY_SCALE)
    pr = patch_keys - pq * _KEY_SCALE
    counts = np.asarray(patch_counts, np.float64).reshape(-1, LEAF_HEXES, 6)
    pi, li = np.nonzero(counts.sum(axis=2) > 0)
    q = pq[pi] * LEAF_SIDE + li // LEAF_SIDE
    r = pr[pi] * LEAF_SIDE + li % LEAF_SIDE
    tmap = TransitionMap.from_arrays(np.stack([q, r], axis=1), counts[pi, li], radius, alpha)
    return tmap.with_hexes(np.array([start_qr], np.int64))


def deal(free: np.ndarray, n_chunks: int) -> tuple[np.ndarray, np.ndarray]:
    """Deal free indices round-robin to n_chunks equal stacks, lowest on top (a few left over until the
    next sweep): every chunk reuses the lowest free rows first, so the rows in use stay few and warm
    in the cache and the pools' untouched tails are never paged in."""
    per = len(free) // (n_chunks * DEAL_RUN) * DEAL_RUN
    runs = free[: per * n_chunks].reshape(per // DEAL_RUN, n_chunks, DEAL_RUN).transpose(1, 0, 2)
    stacks = np.ascontiguousarray(runs.reshape(n_chunks, per)[:, ::-1], dtype=np.int32)
    return stacks, np.full(n_chunks, per, np.int64)


def reserve(n: int, row_shape: tuple, dtype) -> np.ndarray:
    """An (n, *row_shape) array of fresh anonymous memory (zeros; a page is only backed once written)."""
    dtype = np.dtype(dtype)
    buf = mmap.mmap(-1, max(1, n * math.prod(row_shape) * dtype.itemsize))
    return np.frombuffer(buf, dtype, count=n * math.prod(row_shape)).reshape(n, *row_shape)


def build_hash(keys: np.ndarray, cap: int) -> tuple[np.ndarray, np.ndarray]:
    """Open-addressing table (cap slots, a power of 2) of ``keys`` and the row of each: the step
    kernel's lookup of a prior map's hexagons."""
    table = np.full(cap, EMPTY_KEY, np.int64)
    rows = np.zeros(cap, np.int32)
    _fill_hash(np.asarray(keys, np.int64), table, rows)
    return table, rows


@njit(cache=True)
def _fill_hash(keys, table, rows):
    mask = table.shape[0] - 1
    for i in range(keys.shape[0]):
        s = hash_slot(keys[i], mask)
        while table[s] != EMPTY_KEY:
            s = (s + 1) & mask
        table[s] = keys[i]
        rows[s] = i
