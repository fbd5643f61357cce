"""The vectorised SeedSequence port (`jahir_sim.seeds`) against numpy's own SeedSequence."""

from __future__ import annotations

import numpy as np
import pytest

from jahir_sim.seeds import child_seed, child_seeds


@pytest.mark.parametrize("root", [0, 1, 7, 2**32 - 1, 2**32, 2**40 + 5, 2**130 + 17])
@pytest.mark.parametrize("prefix", [(), (3,), (1, 2, 3, 4), (2**32 - 1, 0, 5, 9), (2**33, 1), tuple(range(9))])
def test_child_seeds_equal_numpy_seed_sequence(root: int, prefix: tuple[int, ...]) -> None:
    rng = np.random.default_rng(root % 1000 + len(prefix))
    indices = np.concatenate([np.arange(12), rng.integers(0, 2**32, 30), [2**32 - 1]])
    expected = [int(np.random.SeedSequence(root, spawn_key=(*prefix, int(i))).generate_state(1, np.uint64)[0] >> 1)
                for i in indices]
    got = child_seeds(root, prefix, indices)
    assert got.dtype == np.int64
    assert got.tolist() == expected
    assert [child_seed(root, prefix, int(i)) for i in indices[:5]] == expected[:5]
    assert (got >= 0).all()  # 63 bits: fits Parquet int64


def test_child_seeds_edge_cases() -> None:
    assert child_seeds(1, (1, 2), []).shape == (0,)
    assert child_seeds(1, (1, 2), [5, 5]).tolist() == [child_seed(1, (1, 2), 5)] * 2
    assert len(set(child_seeds(1, (1, 2), np.arange(10_000)).tolist())) == 10_000
    with pytest.raises(ValueError, match=r"seed indices must be in 0\.\.4294967295 \(got -1\.\.3\)"):
        child_seeds(1, (), [3, -1])
    with pytest.raises(ValueError, match="seed indices must be in"):
        child_seeds(1, (), [2**32])
    with pytest.raises(ValueError, match="seed entropy must be ≥ 0"):
        child_seeds(-1, (), [0])
