"""Many episode seeds at once: `numpy.random.SeedSequence` children, computed as arrays.

A sweep gives episode i of a seed set the integer

    int(SeedSequence(root, spawn_key=(*prefix, i)).generate_state(1, numpy.uint64)[0] >> 1)

(`jahir_sim.sweep`, module docstring). Building one SeedSequence object per episode costs ~10 µs
of pure Python, as much as the timing-mode episode itself. `child_seeds` computes the same numbers
for a whole array of indices: SeedSequence's hash (a port of O'Neill's `seed_seq_fe`, in numpy's
`bit_generator.pyx`) mixes the entropy words one after the other, and the index is the last word,
so everything before it is shared and only the last mixing round and `generate_state` are done per
episode, vectorised in uint32 arithmetic.

`child_seeds` checks its first result against numpy's own SeedSequence on every call, so a numpy
that ever changed the algorithm would raise instead of silently changing every seed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["child_seed", "child_seeds"]

# numpy/random/bit_generator.pyx
_POOL_SIZE = 4
_INIT_A = 0x43B0D7E5
_MULT_A = 0x931E8875
_INIT_B = 0x8B51F9DD
_MULT_B = 0x58F38DED
_MIX_MULT_L = 0xCA01F9DD
_MIX_MULT_R = 0x4973F715
_XSHIFT = 16
_MASK = 0xFFFFFFFF


def child_seed(root: int, prefix: Sequence[int], index: int) -> int:
    """The seed of one child, with numpy's SeedSequence itself (the reference)."""
    child = np.random.SeedSequence(root, spawn_key=(*prefix, index))
    return int(child.generate_state(1, np.uint64)[0] >> np.uint64(1))


def _words(n: int) -> list[int]:
    """An int as little-endian uint32 words (SeedSequence's `_int_to_uint32_array`; 0 -> [0])."""
    if n < 0:
        raise ValueError(f"seed entropy must be ≥ 0 (got {n})")
    out = [n & _MASK]
    n >>= 32
    while n:
        out.append(n & _MASK)
        n >>= 32
    return out


class _Hash:
    """SeedSequence's `hashmix` with its running constant (the constant depends on the call count only)."""

    def __init__(self) -> None:
        self.const = _INIT_A

    def next_const(self) -> int:
        value = self.const
        self.const = (self.const * _MULT_A) & _MASK
        return value

    def mix_scalar(self, value: int) -> int:
        value ^= self.next_const()
        value = (value * self.const) & _MASK
        return value ^ (value >> _XSHIFT)

    def mix_array(self, value: NDArray[np.uint32]) -> NDArray[np.uint32]:
        value = value ^ np.uint32(self.next_const())
        value = value * np.uint32(self.const)
        return value ^ (value >> np.uint32(_XSHIFT))


def _mix(x: int, y: int) -> int:
    result = (_MIX_MULT_L * x - _MIX_MULT_R * y) & _MASK
    return result ^ (result >> _XSHIFT)


def _mix_array(x: NDArray[np.uint32], y: NDArray[np.uint32]) -> NDArray[np.uint32]:
    result = np.uint32(_MIX_MULT_L) * x - np.uint32(_MIX_MULT_R) * y
    return result ^ (result >> np.uint32(_XSHIFT))


def child_seeds(root: int, prefix: Sequence[int], indices: ArrayLike) -> NDArray[np.int64]:
    """`child_seed(root, prefix, i)` for every i of `indices` (each in 0 … 2**32 − 1), as int64.

    Raises:
        ValueError: an index outside 0 … 2**32 − 1 (it would be more than one entropy word), or
            numpy's SeedSequence disagrees with this port (a numpy that changed the algorithm).
    """
    idx = np.asarray(indices, dtype=np.int64).reshape(-1)
    if idx.size == 0:
        return np.zeros(0, dtype=np.int64)
    if idx.min() < 0 or idx.max() > _MASK:
        raise ValueError(f"seed indices must be in 0..{_MASK} (got {idx.min()}..{idx.max()})")
    run = _words(int(root))
    run += [0] * max(0, _POOL_SIZE - len(run))  # SeedSequence pads the run entropy when there is a spawn key
    shared = run + [w for p in prefix for w in _words(int(p))]  # every entropy word but the index
    h = _Hash()
    pool = [h.mix_scalar(shared[i]) for i in range(_POOL_SIZE)]
    for src in range(_POOL_SIZE):
        for dst in range(_POOL_SIZE):
            if src != dst:
                pool[dst] = _mix(pool[dst], h.mix_scalar(pool[src]))
    for word in shared[_POOL_SIZE:]:
        for dst in range(_POOL_SIZE):
            pool[dst] = _mix(pool[dst], h.mix_scalar(word))
    last = idx.astype(np.uint32)
    with np.errstate(over="ignore"):
        pools = [_mix_array(np.full(idx.size, pool[dst], dtype=np.uint32), h.mix_array(last))
                 for dst in range(_POOL_SIZE)]
        # generate_state(1, uint64): two uint32 words from pool[0], pool[1], little-endian
        const = _INIT_B
        state: list[NDArray[np.uint32]] = []
        for pooled in pools[:2]:
            mixed = pooled ^ np.uint32(const)
            const = (const * _MULT_B) & _MASK
            mixed = mixed * np.uint32(const)
            state.append(np.asarray(mixed ^ (mixed >> np.uint32(_XSHIFT)), dtype=np.uint32))
    low, high = state[0].astype(np.uint64), state[1].astype(np.uint64)
    out: NDArray[np.int64] = ((low | (high << np.uint64(32))) >> np.uint64(1)).astype(np.int64)
    reference = child_seed(root, prefix, int(idx[0]))
    if int(out[0]) != reference:
        raise ValueError(f"numpy {np.__version__}'s SeedSequence no longer matches jahir_sim.seeds "
                         f"(index {int(idx[0])}: {reference} vs {int(out[0])}); report it, the port needs updating")
    return out
