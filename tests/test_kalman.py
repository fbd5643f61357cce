"""The batched Kalman timer against filterpy's KalmanFilter, and batched against looped."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from jahir_sim.timing.kalman import FilterOutput, KalmanParams, KalmanTimer, run_filter


def _random_psd(rng: np.random.Generator, scale: float) -> np.ndarray:
    a = rng.normal(size=(2, 2)) * scale
    return a @ a.T + np.eye(2) * 1e-3 * scale**2


def _random_params(rng: np.random.Generator) -> KalmanParams:
    return KalmanParams(
        x0=rng.normal([5.0, 1.5], [2.0, 0.5]),
        Q=_random_psd(rng, rng.uniform(0.05, 1.0)),
        r=float(rng.uniform(0.1, 5.0)),
        P0=_random_psd(rng, rng.uniform(0.1, 2.0)),
    )


def _filterpy_run(params: KalmanParams, bolts: np.ndarray, durations: np.ndarray) -> dict[str, np.ndarray]:
    """The same sequence through filterpy, one step at a time (H set per step, as it varies with u)."""
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.x = params.x0.reshape(2, 1).copy()
    kf.P = params.p0.copy()
    kf.Q = params.Q.copy()
    kf.R = np.array([[params.r]])
    kf.F = np.eye(2)
    out: dict[str, list] = {"predicted": [], "sigma": [], "sigma_total": [], "x_post": [], "P_post": []}
    for u, z in zip(bolts, durations, strict=True):
        kf.H = np.array([[1.0, u]])
        kf.predict()
        hph = (kf.H @ kf.P_prior @ kf.H.T).item()
        out["predicted"].append((kf.H @ kf.x_prior).item())
        out["sigma"].append(np.sqrt(hph))
        out["sigma_total"].append(np.sqrt(hph + params.r))
        kf.update(np.array([[z]]))
        out["x_post"].append(kf.x_post.ravel().copy())
        out["P_post"].append(kf.P_post.copy())
    return {k: np.array(v) for k, v in out.items()}


def _assert_matches(ours: FilterOutput, ref: dict[str, np.ndarray], b: int | None = None) -> None:
    for name in ("predicted", "sigma", "sigma_total", "x_post", "P_post"):
        got = getattr(ours, name) if b is None else getattr(ours, name)[b]
        np.testing.assert_allclose(got, ref[name], rtol=1e-9, atol=1e-9, err_msg=name)


def test_against_filterpy_on_random_sequences() -> None:
    rng = np.random.default_rng(20260101)
    for _ in range(40):
        params = _random_params(rng)
        n_seq, n_steps = int(rng.integers(1, 6)), int(rng.integers(1, 40))
        bolts = rng.integers(1, 6, size=(n_seq, n_steps)).astype(float)
        true = params.x0 + rng.normal(0, 1, size=(n_seq, 2))
        durations = true[:, :1] + true[:, 1:] * bolts + rng.normal(0, np.sqrt(params.r), size=bolts.shape)
        ours = run_filter(params, bolts, durations)
        assert ours.predicted.shape == (n_seq, n_steps)
        assert ours.P_post.shape == (n_seq, n_steps, 2, 2)
        for b in range(n_seq):
            _assert_matches(ours, _filterpy_run(params, bolts[b], durations[b]), b)


def test_single_sequence_is_the_batch_of_one() -> None:
    rng = np.random.default_rng(3)
    params = _random_params(rng)
    bolts = rng.integers(1, 6, size=30).astype(float)
    durations = params.x0[0] + params.x0[1] * bolts + rng.normal(0, 1, size=30)
    single = run_filter(params, bolts, durations)
    batch = run_filter(params, bolts[None], durations[None])
    assert single.predicted.shape == (30,)
    assert single.x_post.shape == (30, 2)
    for name in ("predicted", "sigma", "sigma_total", "x_post", "P_post"):
        np.testing.assert_array_equal(getattr(single, name), getattr(batch, name)[0])
    _assert_matches(single, _filterpy_run(params, bolts, durations))


def test_first_forecast_uses_p0_plus_q_and_x0() -> None:
    params = KalmanParams(x0=np.array([4.0, 2.0]), Q=np.diag([1.0, 0.25]), r=2.0, P0=np.diag([3.0, 0.75]))
    out = run_filter(params, np.array([3.0]), np.array([12.0]))
    # ẑ = 4 + 2·3 = 10; H (P0 + Q) Hᵀ = 4 + 9·1 = 13
    assert out.predicted[0] == pytest.approx(10.0, abs=1e-12)
    assert out.sigma[0] == pytest.approx(np.sqrt(13.0), abs=1e-12)
    assert out.sigma_total[0] == pytest.approx(np.sqrt(15.0), abs=1e-12)
    # K = P Hᵀ / s = [4, 3] / 15, x̂ = x0 + K (12 − 10)
    np.testing.assert_allclose(out.x_post[0], [4.0 + 8.0 / 15.0, 2.0 + 6.0 / 15.0], atol=1e-12)


def test_batched_equals_looped_and_nan_padding_equals_shorter_sequence() -> None:
    rng = np.random.default_rng(11)
    params = _random_params(rng)
    lengths = [30, 1, 17, 29, 5, 30, 12]
    n_steps = max(lengths)
    bolts = np.full((len(lengths), n_steps), np.nan)
    durations = np.full((len(lengths), n_steps), np.nan)
    seqs = []
    for b, n in enumerate(lengths):
        u = rng.integers(1, 6, size=n).astype(float)
        z = rng.uniform(3.0, 25.0, size=n)
        seqs.append((u, z))
        bolts[b, :n], durations[b, :n] = u, z
    batched = run_filter(params, bolts, durations)
    for b, (u, z) in enumerate(seqs):
        alone = run_filter(params, u, z)
        n = len(u)
        for name in ("predicted", "sigma", "sigma_total", "x_post", "P_post"):
            np.testing.assert_allclose(getattr(batched, name)[b, :n], getattr(alone, name), rtol=1e-13, atol=1e-13)
        # after the end of a sequence: state frozen, covariance grows by Q per padded step, nothing NaN
        if n < n_steps:
            np.testing.assert_array_equal(batched.x_post[b, n:], np.broadcast_to(alone.x_post[-1], (n_steps - n, 2)))
            expected_p = alone.P_post[-1] + np.arange(1, n_steps - n + 1)[:, None, None] * params.Q
            np.testing.assert_allclose(batched.P_post[b, n:], expected_p, rtol=1e-13, atol=1e-13)
            assert np.all(np.isnan(batched.predicted[b, n:]))  # NaN bolts → no forecast


def test_nan_duration_with_real_bolts_is_a_step_without_measurement() -> None:
    params = KalmanParams(x0=np.array([5.0, 1.0]), Q=np.diag([0.5, 0.1]), r=1.0)
    bolts = np.array([2.0, 3.0, 4.0])
    out = run_filter(params, bolts, np.array([8.0, np.nan, 9.0]))
    np.testing.assert_array_equal(out.x_post[1], out.x_post[0])
    np.testing.assert_allclose(out.P_post[1], out.P_post[0] + params.Q, atol=1e-15)
    assert np.isfinite(out.predicted[1])  # the forecast of an unmeasured step is still reported


def test_nan_bolts_under_a_measurement_is_refused() -> None:
    params = KalmanParams(x0=np.array([5.0, 1.0]), Q=np.eye(2), r=1.0)
    with pytest.raises(ValueError, match="bolts must be finite wherever a duration is given"):
        run_filter(params, np.array([1.0, np.nan]), np.array([3.0, 4.0]))


def test_forecast_is_pure_and_update_steps_like_run_filter() -> None:
    rng = np.random.default_rng(5)
    params = _random_params(rng)
    bolts = rng.integers(1, 6, size=(4, 10)).astype(float)
    durations = rng.uniform(3, 20, size=(4, 10))
    ref = run_filter(params, bolts, durations)
    timer = KalmanTimer(params, batch=4)
    for k in range(10):
        first = timer.forecast(bolts[:, k])
        second = timer.forecast(bolts[:, k])
        for a, b in zip(first, second, strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(first[0], ref.predicted[:, k])
        timer.update(bolts[:, k], durations[:, k])
        np.testing.assert_array_equal(timer.P, ref.P_post[:, k])


def test_params_validation_messages() -> None:
    q = np.eye(2)
    with pytest.raises(ValueError, match=r"^x0: must be finite numbers \(got \[nan, 1.0\]\)$"):
        KalmanParams(x0=np.array([np.nan, 1.0]), Q=q, r=1.0)
    with pytest.raises(ValueError, match=r"^r: must be a finite number > 0 \(got 0.0\)$"):
        KalmanParams(x0=np.zeros(2), Q=q, r=0.0)
    with pytest.raises(ValueError, match=r"^Q: must be positive semi-definite"):
        KalmanParams(x0=np.zeros(2), Q=np.diag([1.0, -1.0]), r=1.0)
    with pytest.raises(ValueError, match=r"^P0: must be a 2×2 matrix \(got shape \(3,\)\)$"):
        KalmanParams(x0=np.zeros(2), Q=q, r=1.0, P0=np.ones(3))
    p = KalmanParams.from_dict({"x0": [1, 2], "Q": [[1, 0], [0, 2]], "r": 3})
    np.testing.assert_array_equal(p.p0, p.Q)  # P0 defaults to Q
    assert KalmanParams.from_dict(p.to_dict()).to_dict() == p.to_dict()


def test_update_after_the_forecast_of_the_same_bolts_equals_a_fresh_update() -> None:
    """update() reuses the prediction its forecast() of the same bolts array computed: the state must be
    exactly that of an update without a forecast (and of one given another array of the same values)."""
    rng = np.random.default_rng(8)
    params = _random_params(rng)
    bolts = rng.integers(1, 6, size=(5, 12)).astype(float)
    durations = rng.uniform(3, 20, size=(5, 12))
    reused, fresh = KalmanTimer(params, batch=5), KalmanTimer(params, batch=5)
    for k in range(12):
        u = np.ascontiguousarray(bolts[:, k])
        reused.forecast(u)
        reused.update(u, durations[:, k])
        fresh.update(u.copy(), durations[:, k])
        np.testing.assert_array_equal(reused.x, fresh.x)
        np.testing.assert_array_equal(reused.P, fresh.P)
    ref = run_filter(params, bolts, durations)
    np.testing.assert_allclose(reused.P, ref.P_post[:, -1], rtol=1e-12)
