"""The human's uniforms: a counter-based stream per episode seed, drawn for many seeds at once (numpy).

Uniform j (j = 0, 1, …) of episode `seed` is

    key   = fmix64(seed)                                   (MurmurHash3's 64-bit finaliser)
    x_j   = splitmix64(key + (j + 1)·γ  mod 2⁶⁴),  γ = 0x9E3779B97F4A7C15
    u_j   = (x_j >> 11) · 2⁻⁵³                             (a double in [0, 1), as numpy's `random()`)

i.e. Steele, Lea & Flood's SplitMix64 (Java 8's `SplittableRandom`; it passes TestU01's BigCrush)
started at a hashed seed. Each number is a pure function of (seed, j): a whole batch's block is a
handful of uint64 array operations over a (B, n) grid (`uniform_block`), or over the rows of the
uniforms wanted, one uniform j of every seed a row (`uniform_columns`, `StreamRows`: what the
batched draw reads, and only that), with no Python object per episode, and no episode's numbers
can depend on the batch, the worker, the backend or on which other numbers were drawn. This replaced
`numpy.random.default_rng(seed).random(n)` (issue 16): building a Generator costs ~9 µs per
episode, more than the whole timing episode may; an exact vectorised port of numpy's PCG64 was
measured at ~8 µs per 220-uniform episode (its 128-bit multiply is ~35 uint64 operations per number),
SplitMix64 needs ~10.

`uniforms` is the definition in plain Python integers (the independent reference the tests compare
`uniform_block` with); seeds ≥ 2⁶⁴ are folded 64 bits at a time by the same finaliser and take
that slow path.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["BlockStream", "StreamRows", "uniform_block", "uniform_columns", "uniforms"]

FloatArray = NDArray[np.float64]

_M64 = (1 << 64) - 1
_GAMMA = 0x9E3779B97F4A7C15
_SM1, _SM2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB  # splitmix64's mixer
_FM1, _FM2 = 0xFF51AFD7ED558CCD, 0xC4CEB9FE1A85EC53  # MurmurHash3 fmix64
_SCALE = 1.0 / (1 << 53)
_CHUNK_BYTES = 1 << 18  # rows per pass: the working set of a chunk stays in the L2 cache


def _fmix(x: int) -> int:
    x ^= x >> 33
    x = (x * _FM1) & _M64
    x ^= x >> 33
    x = (x * _FM2) & _M64
    return x ^ (x >> 33)


def _key(seed: int) -> int:
    if seed < 0:
        raise ValueError(f"seed must be ≥ 0 (got {seed})")
    key = _fmix(seed & _M64)
    seed >>= 64
    while seed:  # seeds beyond 64 bits: fold the next word in
        key = _fmix(key ^ (seed & _M64))
        seed >>= 64
    return key


def uniforms(seed: int, n: int) -> list[float]:
    """The first n uniforms of `seed`'s stream, in plain Python integers (the reference definition)."""
    key = _key(int(seed))
    out = []
    for j in range(n):
        z = (key + (j + 1) * _GAMMA) & _M64
        z = ((z ^ (z >> 30)) * _SM1) & _M64
        z = ((z ^ (z >> 27)) * _SM2) & _M64
        z ^= z >> 31
        out.append((z >> 11) * _SCALE)
    return out


def _keys(seeds: NDArray[np.uint64]) -> NDArray[np.uint64]:
    x = seeds.copy()
    for mult in (_FM1, _FM2):
        x ^= x >> np.uint64(33)
        x *= np.uint64(mult)
    x ^= x >> np.uint64(33)
    return x


def _seed_array(seeds: Sequence[int] | NDArray[np.integer]) -> NDArray[np.uint64] | None:
    """The seeds as uint64 (numpy's C conversion, no Python loop), None if one is ≥ 2⁶⁴.

    Raises:
        ValueError: a negative or non-integer seed.
    """
    if isinstance(seeds, np.ndarray):
        if seeds.size and seeds.dtype.kind not in "iu":
            raise ValueError(f"seeds must be integers ≥ 0 (got dtype {seeds.dtype})")
        if seeds.size and seeds.dtype.kind == "i" and int(seeds.min()) < 0:
            raise ValueError(f"seeds must be integers ≥ 0 (got {int(seeds.min())})")
        return seeds.astype(np.uint64).reshape(-1)
    try:
        return np.array(seeds, dtype=np.uint64).reshape(-1)
    except OverflowError:  # negative, or beyond 64 bits
        ints = [int(s) for s in seeds]
        if min(ints) < 0:
            raise ValueError(f"seeds must be integers ≥ 0 (got {min(ints)})") from None
        return None
    except (TypeError, ValueError):
        raise ValueError("seeds must be integers ≥ 0") from None


def uniform_block(seeds: Sequence[int] | NDArray[np.integer], n: int) -> FloatArray:
    """(B, n): row i is `uniforms(seeds[i], n)`, computed as uint64 array operations."""
    arr = _seed_array(seeds)
    if arr is None:  # a seed beyond 64 bits: the reference, one seed at a time
        out = np.empty((len(seeds), n))
        for i, s in enumerate(seeds):
            out[i] = uniforms(int(s), n)
        return out
    return _block(_keys(arr), np.arange(1, n + 1, dtype=np.uint64))


def uniform_columns(seeds: Sequence[int] | NDArray[np.integer], index: NDArray[np.integer]) -> FloatArray:
    """(len(index), B): row j holds uniform `index[j]` of every seed's stream, i.e.
    `uniform_block(seeds, n)[:, index].T` (n > max(index)) without the rest of the block. The layout
    of a batch's array operations that read one uniform of every episode at a time (a contiguous row
    each, `human.durations.cohort_from_columns`)."""
    return StreamRows(seeds).rows(index)


class StreamRows:
    """The streams of a batch of seeds, drawn a row at a time (`uniform_columns`) and only where
    asked: `rows(index)` are uniforms `index` of every seed. The seeds are hashed once; each number
    is a pure function of (seed, its index), so drawing some rows and not others changes none."""

    def __init__(self, seeds: Sequence[int] | NDArray[np.integer]) -> None:
        arr = _seed_array(seeds)
        self._seeds = seeds
        self._keys = None if arr is None else _keys(arr)

    @property
    def size(self) -> int:
        """The number of seeds (the rows' length)."""
        return len(self._seeds) if self._keys is None else int(self._keys.shape[0])

    def rows(self, index: NDArray[np.integer]) -> FloatArray:
        """(len(index), B): uniform `index[j]` of every seed's stream in row j."""
        counters = np.asarray(index, dtype=np.uint64).reshape(-1) + np.uint64(1)
        if self._keys is None:  # a seed beyond 64 bits: the reference, one seed at a time
            n = int(counters.max(initial=0))
            return np.ascontiguousarray(uniform_block(self._seeds, n)[:, counters.astype(np.int64) - 1].T)
        return _block(self._keys, counters, transposed=True)


def _block(keys: NDArray[np.uint64], counters: NDArray[np.uint64], transposed: bool = False) -> FloatArray:
    """Uniform number counters[j] − 1 of each key's stream, (B, len(counters)) (`transposed`:
    (len(counters), B)), a cache-sized chunk at a time, in place."""
    b, m = keys.shape[0], counters.shape[0]
    out = np.empty((m, b) if transposed else (b, m))
    steps = counters * np.uint64(_GAMMA)
    # chunks of whole rows of `out`: the rows of episodes (B, m), or of counters (m, B), whose long
    # rows keep the broadcast add of the keys and the counters' steps fast
    width = b if transposed else m
    rows = max(1, _CHUNK_BYTES // (8 * max(width, 1)))
    z = np.empty((min(rows, out.shape[0]), width), dtype=np.uint64)
    t = np.empty_like(z)
    s30, s27, s31, s11 = (np.uint64(v) for v in (30, 27, 31, 11))
    m1, m2 = np.uint64(_SM1), np.uint64(_SM2)
    for lo in range(0, out.shape[0], rows):
        hi = min(out.shape[0], lo + rows)
        zc, tc, oc = z[: hi - lo], t[: hi - lo], out[lo:hi]
        if transposed:
            np.add(keys[None, :], steps[lo:hi, None], out=zc)
        else:
            np.add(keys[lo:hi, None], steps[None, :], out=zc)
        np.right_shift(zc, s30, out=tc)
        np.bitwise_xor(zc, tc, out=zc)
        np.multiply(zc, m1, out=zc)
        np.right_shift(zc, s27, out=tc)
        np.bitwise_xor(zc, tc, out=zc)
        np.multiply(zc, m2, out=zc)
        np.right_shift(zc, s31, out=tc)
        np.bitwise_xor(zc, tc, out=zc)
        np.right_shift(zc, s11, out=zc)
        np.copyto(oc, zc.view(np.int64))  # < 2⁵³ now: exact, and int64 → double converts faster than uint64
        oc *= _SCALE
    return out


class BlockStream:
    """A precomputed block read in order: `random(k)` returns the next k uniforms (the part of the
    `numpy.random.Generator` interface the human's population model uses, `rng.random(k)`)."""

    def __init__(self, block: FloatArray) -> None:
        self.block = np.asarray(block, dtype=np.float64)
        self.pos = 0

    def random(self, size: int) -> FloatArray:
        if self.pos + size > self.block.shape[0]:
            raise ValueError(f"stream exhausted: {size} more uniforms asked after {self.pos} of {self.block.shape[0]}")
        out = self.block[self.pos : self.pos + size]
        self.pos += size
        return out
