"""The replication statistics against hand-computed and independently recomputed values."""

from __future__ import annotations

import numpy as np
import pytest

from jahir_sim.human.durations import Population, load_preset, sample_cohort
from jahir_sim.replicate import (
    PAPER,
    STATISTICS,
    cohort_statistics,
    evaluate,
    fit_batch,
    fit_loso,
    r_squared,
    replicate,
)
from jahir_sim.timing.fit import fit_params
from jahir_sim.timing.kalman import KalmanParams, run_filter

POP = Population(learning_amplitude=4.0, learning_decay=2.0, disturbance_rate=0.02, disturbance_median=6.0)


def _rows(u: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, ...]:
    """(S, T, K) arrays as rows subject, trial, bolts, duration."""
    s, t, _ = np.meshgrid(*(np.arange(n) for n in u.shape), indexing="ij")
    return s.reshape(-1).astype(str), t.reshape(-1), u.reshape(-1), z.reshape(-1)


def test_fit_batch_and_fit_loso_equal_fit_params() -> None:
    c = sample_cohort(POP, 9, 6, 5, np.random.default_rng(0))
    u, z = c.bolts.astype(float), c.duration
    ref = fit_params(*_rows(u, z)).params
    got = fit_batch(u, z)
    np.testing.assert_allclose(got.x0, ref.x0, rtol=1e-12)
    np.testing.assert_allclose(np.diag(got.q), ref.Q, rtol=1e-12)
    assert float(got.r) == pytest.approx(ref.r, rel=1e-12)
    loso = fit_loso(u, z)
    for s in (0, 4, 8):
        keep = np.arange(9) != s
        ref_s = fit_params(*_rows(u[keep], z[keep])).params
        np.testing.assert_allclose(loso.x0[s], ref_s.x0, rtol=1e-12)
        np.testing.assert_allclose(np.diag(loso.q[s]), ref_s.Q, rtol=1e-12)
        assert float(loso.r[s]) == pytest.approx(ref_s.r, rel=1e-12)


def test_statistics_on_a_hand_computed_case() -> None:
    # Two subjects, four steps. Subject lines: a: z = 1 + 2u exactly except the last step (+1);
    # b: z = 3 + u exactly.
    u = np.array([[1.0, 2.0, 1.0, 2.0], [1.0, 2.0, 1.0, 2.0]])
    z = np.array([[3.0, 5.0, 3.0, 6.0], [4.0, 5.0, 4.0, 5.0]])
    predicted = np.array([[4.0, 4.0, 3.0, 5.0], [4.0, 6.0, 4.0, 4.0]])
    pooled = np.full_like(z, 4.5)
    st = cohort_statistics(u, z, predicted, pooled)
    mean = z.mean()  # 35 / 8
    ss_tot = float(np.sum((z - mean) ** 2))
    assert st["mean_duration"] == pytest.approx(4.375)
    # Subject a's OLS: points (1,3),(2,5),(1,3),(2,6): slope 2.5, offset 0.5; residuals 0,-0.5,0,0.5.
    assert st["r2_subject"] == pytest.approx(1 - 0.5 / ss_tot)
    assert st["r2_pooled"] == pytest.approx(1 - float(np.sum((z - 4.5) ** 2)) / ss_tot)
    err = z - predicted  # [-1, 1, 0, 1], [0, -1, 0, 1]
    assert st["rms_all"] == pytest.approx(np.sqrt(5 / 8))
    assert st["rms_after_adaptation"] == pytest.approx(np.sqrt(2 / 4))  # steps 3, 4: 0, 1, 0, 1
    assert st["relative_accuracy"] == pytest.approx(np.sqrt(0.5) / 4.375)
    late = z[:, 2:]
    assert st["r2_kalman"] == pytest.approx(1 - 2 / float(np.sum((late - late.mean()) ** 2)))
    assert st["rms_pooled_after_adaptation"] == pytest.approx(np.sqrt(np.mean((late - 4.5) ** 2)))
    assert err.shape == (2, 4)
    assert r_squared(np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 3.0])) == 1.0


def _independent(u: np.ndarray, z: np.ndarray) -> tuple[dict[str, float], dict[str, float]]:
    """One cohort (S, T, K) the slow way: fit_params, np.polyfit, run_filter per subject, plain sums."""
    n_s = u.shape[0]
    us, zs = u.reshape(n_s, -1), z.reshape(n_s, -1)
    rows = _rows(u, z)
    params = fit_params(*rows).params
    slope, offset = np.polyfit(us.reshape(-1), zs.reshape(-1), 1)
    ss_tot = float(np.sum((zs - zs.mean()) ** 2))
    ss_subject = 0.0
    for s in range(n_s):
        b, a = np.polyfit(us[s], zs[s], 1)
        ss_subject += float(np.sum((zs[s] - a - b * us[s]) ** 2))

    def kalman_stats(pred: np.ndarray, pooled: np.ndarray) -> dict[str, float]:
        late_z, late_e = zs[:, 2:], (zs - pred)[:, 2:]
        rms_after = float(np.sqrt(np.mean(late_e**2)))
        return {
            "mean_duration": float(zs.mean()),
            "r2_pooled": 1 - float(np.sum((zs - pooled) ** 2)) / ss_tot,
            "r2_subject": 1 - ss_subject / ss_tot,
            "rms_all": float(np.sqrt(np.mean((zs - pred) ** 2))),
            "rms_after_adaptation": rms_after,
            "relative_accuracy": rms_after / float(zs.mean()),
            "r2_kalman": 1 - float(np.sum(late_e**2)) / float(np.sum((late_z - late_z.mean()) ** 2)),
            "rms_pooled_after_adaptation": float(np.sqrt(np.mean((zs - pooled)[:, 2:] ** 2))),
        }

    pred = np.array([run_filter(params, us[s], zs[s]).predicted for s in range(n_s)])
    inside = kalman_stats(pred, offset + slope * us)
    pred_l, pooled_l = np.empty_like(zs), np.empty_like(zs)
    for s in range(n_s):
        keep = np.arange(n_s) != s
        p_s: KalmanParams = fit_params(*_rows(u[keep], z[keep])).params
        pred_l[s] = run_filter(p_s, us[s], zs[s]).predicted
        pooled_l[s] = p_s.x0[0] + p_s.x0[1] * us[s]
    return inside, kalman_stats(pred_l, pooled_l)


def test_replicate_json_matches_independent_recomputation() -> None:
    preset = load_preset("paper")
    result = replicate(preset, n_cohorts=3, seed=5)
    d = result.to_dict()
    assert list(d["statistics"]) == list(STATISTICS) == [
        "mean_duration", "r2_pooled", "r2_subject", "rms_all", "rms_after_adaptation",
        "relative_accuracy", "r2_kalman", "rms_pooled_after_adaptation",
    ]
    assert list(d["leave_one_subject_out"]) == list(STATISTICS)
    assert (d["cohorts"], d["seed"], d["preset"]) == (3, 5, "paper")
    # Recompute: the same draws, cohort by cohort, the slow way.
    all_c = sample_cohort(preset.population, 3 * 23, 6, 5, np.random.default_rng(5))
    per_in: dict[str, list[float]] = {k: [] for k in STATISTICS}
    per_lo: dict[str, list[float]] = {k: [] for k in STATISTICS}
    for c in range(3):
        sl = slice(23 * c, 23 * (c + 1))
        inside, loso = _independent(all_c.bolts[sl].astype(float), all_c.duration[sl])
        for k in STATISTICS:
            per_in[k].append(inside[k])
            per_lo[k].append(loso[k])
    for k in STATISTICS:
        assert d["statistics"][k]["paper"] == PAPER[k]
        assert d["statistics"][k]["mean"] == pytest.approx(np.mean(per_in[k]), rel=1e-9)
        assert d["statistics"][k]["std"] == pytest.approx(np.std(per_in[k], ddof=1), rel=1e-6)
        assert d["leave_one_subject_out"][k]["mean"] == pytest.approx(np.mean(per_lo[k]), rel=1e-9)
    assert PAPER["relative_accuracy"] == 0.1803


def test_paper_preset_reproduces_the_papers_table_within_ten_percent() -> None:
    # A statistical fact about the committed calibration (20 fresh cohorts, in-sample).
    preset = load_preset("paper")
    cohorts = sample_cohort(preset.population, 20 * 23, 6, 5, np.random.default_rng(123))
    stats, _, _ = evaluate(cohorts, 20, loso=False)
    for k in STATISTICS:
        assert np.mean(stats[k]) == pytest.approx(PAPER[k], rel=0.10), k
