"""The human's counter-based streams: the vectorised block equals the plain-integer definition, and
each episode's numbers depend on its own seed only."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from jahir_sim.streams import BlockStream, uniform_block, uniform_columns, uniforms


def test_block_equals_the_integer_reference() -> None:
    seeds = [0, 1, 2, 7, 2**31 - 1, 2**32, 2**53 + 1, 2**63 - 1, 2**64 - 1, 123456789012345]
    block = uniform_block(seeds, 300)
    for i, s in enumerate(seeds):
        assert block[i].tolist() == uniforms(s, 300)


def test_chunking_and_dtypes_do_not_change_the_numbers() -> None:
    seeds = np.arange(5000, dtype=np.int64) * 7919 + 3  # more rows than one chunk
    block = uniform_block(seeds, 40)
    assert np.array_equal(block, uniform_block(seeds.astype(np.uint64), 40))
    assert np.array_equal(block, uniform_block(seeds.tolist(), 40))
    for i in (0, 1234, 4999):
        assert block[i].tolist() == uniforms(int(seeds[i]), 40)
    # a row never depends on the rest of the batch
    assert np.array_equal(uniform_block(seeds[1234:1235], 40)[0], block[1234])
    assert np.array_equal(uniform_block(seeds[::-1], 40)[::-1], block)


def test_columns_are_the_blocks_columns() -> None:
    # any order of uniform indices, more episodes than one chunk of rows, and the >64-bit slow path
    seeds = np.arange(3000, dtype=np.int64) * 104729 + 11
    index = np.random.default_rng(0).permutation(70)[:50]
    block = uniform_block(seeds, 70)
    columns = uniform_columns(seeds, index)
    assert columns.shape == (50, 3000) and columns.flags.c_contiguous
    assert np.array_equal(columns, block[:, index].T)
    big = [2**64, 5]
    assert np.array_equal(uniform_columns(big, index), uniform_block(big, 70)[:, index].T)
    assert uniform_columns([7], np.array([3]))[0, 0] == uniforms(7, 4)[3]


def test_seeds_beyond_64_bits_and_bad_seeds() -> None:
    big = [2**64, 2**70 + 5, 3]
    assert uniform_block(big, 5).tolist() == [uniforms(s, 5) for s in big]
    assert uniforms(2**64, 5) != uniforms(0, 5)  # folded, not truncated
    for bad in ([-1], np.array([-1])):
        with pytest.raises(ValueError, match="seeds must be integers ≥ 0"):
            uniform_block(bad, 3)
    with pytest.raises(ValueError, match="seed must be ≥ 0"):
        uniforms(-1, 3)


def test_uniforms_look_uniform_and_independent() -> None:
    # consecutive seeds (the worst case for a weak seeding): uniform margins, no correlation
    # between neighbouring seeds' streams or between neighbouring numbers of a stream
    u = uniform_block(np.arange(20000), 64)
    assert u.min() >= 0.0 and u.max() < 1.0
    assert stats.kstest(u.reshape(-1), "uniform").pvalue > 1e-3
    counts = np.histogram(u.reshape(-1), bins=100, range=(0, 1))[0]
    assert stats.chisquare(counts).pvalue > 1e-3
    for a, b in ((u[:-1].reshape(-1), u[1:].reshape(-1)), (u[:, :-1].reshape(-1), u[:, 1:].reshape(-1))):
        assert abs(np.corrcoef(a, b)[0, 1]) < 4.0 / np.sqrt(a.size)  # 4 sd of the null


def test_block_stream_reads_in_order_and_refuses_to_run_past_its_end() -> None:
    stream = BlockStream(np.arange(5.0))
    assert stream.random(2).tolist() == [0.0, 1.0]
    assert stream.random(3).tolist() == [2.0, 3.0, 4.0]
    with pytest.raises(ValueError, match="stream exhausted"):
        stream.random(1)
