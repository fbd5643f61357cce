"""The paper's fit recipe on cases small enough to compute by hand, and against np.polyfit."""

from __future__ import annotations

import numpy as np
import pytest

from jahir_sim.errors import InputError
from jahir_sim.timing.fit import fit_params, ols

# (subject, trial, bolts, duration). By hand:
#   A: trial 1 = 2 + 1u, trial 2 = 2 + 3u → var offsets 0, var slopes 2;
#      subject line through (1, 4), (2, 6) = 2 + 2u, residuals −1, −2, 1, 2 → var 10/3.
#   B: trial 1 = 0 + 2u, trial 2 = 3 + 1u → var offsets 4.5, var slopes 0.5;
#      subject line through (1, 3), (3, 6) = 1.5 + 1.5u, residuals −1, 0, 1, 0 → var 2/3.
#   C: trials 1, 2 = 0 + 1u → variances 0, 0; trial 3 has one bolt count → skipped;
#      subject line through (1, 1), (2, 3.75) = −1.75 + 2.75u, residuals 0, 0, −1.75, −1.75, 1.25, 2.25
#      → var 12.75 / 5 = 2.55.
#   Q = diag(median(0, 4.5, 0), median(2, 0.5, 0)) = diag(0, 0.5); r = median(10/3, 2/3, 2.55) = 2.55.
#   Pooled: n = 14, Σu = 24, Σz = 55, Σu² = 48, Σuz = 106 → slope = (14·106 − 24·55)/(14·48 − 24²) = 41/24,
#   offset = (55 − 41)/14 = 1.
HAND = [
    ("A", 1, 1, 3), ("A", 1, 2, 4), ("A", 2, 1, 5), ("A", 2, 2, 8),
    ("B", 1, 1, 2), ("B", 1, 3, 6), ("B", 2, 1, 4), ("B", 2, 3, 6),
    ("C", 1, 1, 1), ("C", 1, 2, 2), ("C", 2, 1, 1), ("C", 2, 2, 2), ("C", 3, 2, 5), ("C", 3, 2, 6),
]  # fmt: skip


def _cols(rows: list[tuple]) -> tuple[np.ndarray, ...]:
    s, t, u, z = zip(*rows, strict=True)
    return np.array(s), np.array(t), np.array(u, dtype=float), np.array(z, dtype=float)


def test_hand_computed_case() -> None:
    result = fit_params(*_cols(HAND))
    p = result.params
    np.testing.assert_allclose(p.x0, [1.0, 41.0 / 24.0], atol=1e-12)
    np.testing.assert_allclose(p.Q, np.diag([0.0, 0.5]), atol=1e-12)
    assert p.r == pytest.approx(2.55, abs=1e-12)
    np.testing.assert_array_equal(p.p0, p.Q)
    reason = "only 1 distinct bolt count (2) in its 2 row(s); a per-trial line needs 2"
    assert result.skipped_trials == [{"subject": "C", "trial": 3, "reason": reason}]
    assert result.skipped_subjects == []
    assert result.warnings == [
        "subject C trial 3: skipped for Q (only 1 distinct bolt count (2) in its 2 row(s); a per-trial line needs 2)"
    ]
    assert result.n_rows == 14
    assert result.subjects_in_Q == ["A", "B", "C"]
    assert result.subjects_in_r == ["A", "B", "C"]
    d = result.to_dict()
    assert set(d) >= {"x0", "Q", "r", "P0", "skipped_trials", "skipped_subjects"}
    assert np.asarray(d["P0"]).shape == (2, 2)


def test_row_order_does_not_matter_and_p0_can_be_set() -> None:
    rows = list(HAND)
    np.random.default_rng(0).shuffle(rows)  # type: ignore[arg-type]
    p0 = np.array([[2.0, 0.5], [0.5, 1.0]])
    result = fit_params(*_cols(rows), P0=p0)
    np.testing.assert_allclose(result.params.x0, [1.0, 41.0 / 24.0], atol=1e-12)
    np.testing.assert_allclose(result.params.Q, np.diag([0.0, 0.5]), atol=1e-12)
    assert result.params.r == pytest.approx(2.55, abs=1e-12)
    np.testing.assert_array_equal(result.params.p0, p0)


def test_against_independent_polyfit_computation() -> None:
    rng = np.random.default_rng(42)
    rows: list[tuple] = []
    for s in range(8):
        offset, slope = rng.normal(5, 1.5), rng.normal(1.5, 0.4)
        for t in range(1, 7):
            for _step in range(1, 6):
                u = int(rng.integers(1, 6))
                rows.append((f"S{s}", t, u, offset + slope * u + rng.normal(0, 1.2)))
    # S8: one usable trial only (trial 2 has a single bolt count) → out of Q, still in r.
    rows += [("S8", 1, 1, 4.0), ("S8", 1, 3, 9.0), ("S8", 1, 2, 6.5), ("S8", 2, 4, 11.0), ("S8", 2, 4, 12.0)]
    # S9: two rows → no residual degrees of freedom → out of r; its trials have one row each → out of Q.
    rows += [("S9", 1, 1, 5.0), ("S9", 2, 3, 8.0)]
    subj, tri, u, z = _cols(rows)
    result = fit_params(subj, tri, u, z)

    slope, offset = np.polyfit(u, z, 1)
    np.testing.assert_allclose(result.params.x0, [offset, slope], rtol=1e-10)
    var_off, var_slope, var_res = [], [], []
    for s in [f"S{i}" for i in range(9)]:
        m = subj == s
        sl, of = np.polyfit(u[m], z[m], 1)
        res = z[m] - (of + sl * u[m])
        var_res.append(np.sum((res - res.mean()) ** 2) / (m.sum() - 1))
        if s == "S8":
            continue
        coefs = np.array([np.polyfit(u[m & (tri == t)], z[m & (tri == t)], 1) for t in range(1, 7)])
        var_slope.append(np.var(coefs[:, 0], ddof=1))
        var_off.append(np.var(coefs[:, 1], ddof=1))
    assert len(var_off) == 8  # an even count: the median averages the middle two
    np.testing.assert_allclose(np.diag(result.params.Q), [np.median(var_off), np.median(var_slope)], rtol=1e-10)
    assert result.params.Q[0, 1] == 0.0 and result.params.Q[1, 0] == 0.0
    assert result.params.r == pytest.approx(np.median(var_res), rel=1e-10)
    assert result.subjects_in_Q == [f"S{i}" for i in range(8)]
    assert result.subjects_in_r == [f"S{i}" for i in range(9)]
    assert [(t["subject"], t["trial"]) for t in result.skipped_trials] == [("S8", 2), ("S9", 1), ("S9", 2)]
    assert result.skipped_subjects == [
        {"subject": "S8", "left_out_of": "Q", "reason": "1 usable trial(s), a variance over trials needs 2"},
        {"subject": "S9", "left_out_of": "r", "reason": "2 row(s): a line through 2 points leaves no residual"},
        {"subject": "S9", "left_out_of": "Q", "reason": "0 usable trial(s), a variance over trials needs 2"},
    ]
    assert result.warnings[-3:] == [
        "subject S8: left out of Q's median (1 usable trial(s), a variance over trials needs 2)",
        "subject S9: left out of r's median (2 row(s): a line through 2 points leaves no residual)",
        "subject S9: left out of Q's median (0 usable trial(s), a variance over trials needs 2)",
    ]


def test_ols_is_the_least_squares_line() -> None:
    np.testing.assert_allclose(ols([1, 2, 3], [3, 5, 7]), [1.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(ols([1, 1, 3, 3], [2, 4, 6, 6]), [1.5, 1.5], atol=1e-12)


def test_unfittable_data_are_refused_with_a_reason() -> None:
    one_trial_each = [("A", 1, 1, 3.0), ("A", 1, 2, 5.0), ("A", 1, 3, 6.5), ("B", 1, 1, 2.0), ("B", 1, 3, 7.0)]
    with pytest.raises(InputError, match=r"^no subject has 2 trials with ≥ 2 distinct bolt counts each"):
        fit_params(*_cols(one_trial_each))
    exact = [("A", t, u, 1.0 + 2.0 * u) for t in (1, 2) for u in (1, 2, 3)]
    with pytest.raises(InputError, match=r"^the subjects. durations lie exactly on their lines \(median residual"):
        fit_params(*_cols(exact))
    with pytest.raises(InputError, match=r"^all 3 rows have the same bolt count"):
        fit_params(*_cols([("A", 1, 2, 3.0), ("A", 2, 2, 4.0), ("A", 3, 2, 5.0)]))
