"""Standard normal deviates from raw 64-bit words, inside numba kernels (Marsaglia-Tsang ziggurat).

Why: the FootSLAM step needs three normals per particle and step; numpy's generator makes them on
one thread, most of the time in the per-sample transform, while drawing the raw 64-bit words is
cheap (bench/RESULTS.md, footslam_bench.py). So the filter draws the words from its seeded
``numpy.random.Generator`` (``bit_generator.random_raw``) and the parallel kernel turns each word
into one normal with :func:`normal_from_word`: the same seed gives the same normals whatever the
number of threads.

The ziggurat has 256 layers, as numpy's (``random_standard_normal``): the low 8 bits of a word pick
the layer, the next bit the sign, the next 52 bits the abscissa. 98.5 % of words are accepted at
once; the rest go through the wedge or tail test with further uniforms from a SplitMix64 sequence
seeded by the word, so every word maps to exactly one normal. Tables follow Marsaglia and Tsang
(2000), "The ziggurat method for generating random variables", with numpy's r and v.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_R = 3.6541528853610088  #: the base layer's edge (numpy's ziggurat_nor_r)
_V = 0.00492867323399  #: the area of each layer (numpy's ziggurat_nor_v)
_TWO52 = 2.0**52


def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """k (uint64), w and f of the 256-layer ziggurat for exp(-x^2 / 2) (Marsaglia-Tsang's zigset)."""
    k = np.zeros(256, np.uint64)
    w = np.zeros(256)
    f = np.zeros(256)
    dn = tn = _R
    q = _V / math.exp(-0.5 * dn * dn)
    k[0] = np.uint64((dn / q) * _TWO52)
    k[1] = 0
    w[0] = q / _TWO52
    w[255] = dn / _TWO52
    f[0] = 1.0
    f[255] = math.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = math.sqrt(-2.0 * math.log(_V / dn + math.exp(-0.5 * dn * dn)))
        k[i + 1] = np.uint64((dn / tn) * _TWO52)
        tn = dn
        f[i] = math.exp(-0.5 * dn * dn)
        w[i] = dn / _TWO52
    return k, w, f


KI, WI, FI = _tables()
_MASK52 = np.uint64((1 << 52) - 1)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


@njit(cache=True, inline="always")
def _splitmix(state):
    """SplitMix64: the next state and its output word."""
    state = state + _GOLDEN
    z = state
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return state, z ^ (z >> np.uint64(31))


@njit(cache=True, inline="always")
def _unit(word):
    """A double in [0, 1) from the top 53 bits of a word."""
    return float(word >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _layer(word):
    """Layer, abscissa x (signed) and whether it is accepted at once, from one word."""
    idx = np.int64(word & np.uint64(0xFF))
    r = word >> np.uint64(8)
    rabs = (r >> np.uint64(1)) & _MASK52
    x = float(rabs) * WI[idx]
    if (r & np.uint64(1)) != 0:
        x = -x
    return idx, x, rabs < KI[idx]


@njit(cache=True, inline="always")
def normal_from_word(word):
    """One N(0, 1) deviate from one raw 64-bit word (uint64); deterministic. The accepted-at-once
    path is inlined into the caller, the rare rest is :func:`_rejected`."""
    idx, x, accepted = _layer(word)
    if accepted:
        return x
    return _rejected(word, idx, x)


@njit(cache=True)
def _rejected(word, idx, x):
    """The wedge and tail tests of a word not accepted at once (1.5 % of words)."""
    state = word
    while True:
        if idx == 0:  # the tail beyond r: Marsaglia's exponential rejection
            while True:
                state, a = _splitmix(state)
                state, b = _splitmix(state)
                xx = -math.log1p(-_unit(a)) / _R
                yy = -math.log1p(-_unit(b))
                if yy + yy > xx * xx:
                    return -(_R + xx) if x < 0.0 else _R + xx
        state, a = _splitmix(state)
        if (FI[idx - 1] - FI[idx]) * _unit(a) + FI[idx] < math.exp(-0.5 * x * x):
            return x
        # rejected in the wedge: a fresh layer, sign and abscissa from the sequence
        state, word = _splitmix(state)
        idx, x, accepted = _layer(word)
        if accepted:
            return x


@njit(cache=True)
def normals_from_words(words, out):
    """``out[i] = normal_from_word(words[i])`` (for tests and callers outside a kernel)."""
    for i in range(words.shape[0]):
        out[i] = normal_from_word(words[i])
