"""`fit --method mle`: the likelihood (own filter against statsmodels), recovery of known parameters,
the CLI and the scenario key `timer.method`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from jahir_sim.cli import main
from jahir_sim.errors import InputError
from jahir_sim.scenario import scenario_from_dict
from jahir_sim.timing.fit import fit_table
from jahir_sim.timing.kalman import KalmanParams
from jahir_sim.timing.mle import _pack, _panel_model, fit_mle, innovations_loglik, pad_sequences

TRUTH = KalmanParams(
    x0=np.array([4.0, 2.0]), Q=np.diag([0.4, 0.1]), r=1.5, P0=np.array([[0.6, -0.2], [-0.2, 0.3]])
)


def _simulate(params: KalmanParams, n_subjects: int, n_steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Sequences drawn from the filter's own model: x_0 ~ N(x0, P0), random walk with Q, noise r."""
    rng = np.random.default_rng(seed)
    u = rng.integers(1, 6, size=(n_subjects, n_steps)).astype(float)
    x = rng.multivariate_normal(params.x0, params.p0, size=n_subjects)
    z = np.empty((n_subjects, n_steps))
    for k in range(n_steps):
        x = x + rng.multivariate_normal(np.zeros(2), params.Q, size=n_subjects)
        z[:, k] = x[:, 0] + x[:, 1] * u[:, k] + rng.normal(0.0, np.sqrt(params.r), n_subjects)
    return u, z


def test_own_loglik_equals_statsmodels_panel_and_per_subject_sum() -> None:
    u, z = _simulate(TRUTH, 6, 12, seed=4)
    z[2, 9:] = np.nan  # a shorter subject (padding)
    u[2, 9:] = np.nan
    ours = innovations_loglik(TRUTH, u, z)
    per_subject = sum(innovations_loglik(TRUTH, u[b : b + 1], z[b : b + 1]) for b in range(6))
    assert ours == pytest.approx(per_subject, rel=1e-12)
    model = _panel_model(u, z, _pack(TRUTH, 1.0), 1.0)
    theirs = float(model.loglike(model.transform_params(_pack(TRUTH, 1.0))))
    assert ours == pytest.approx(theirs, rel=1e-9)


def test_mle_recovers_r_and_q_within_10_percent_on_200_by_30() -> None:
    u, z = _simulate(TRUTH, 200, 30, seed=1)
    start = KalmanParams(x0=np.array([3.0, 2.5]), Q=np.diag([1.0, 0.2]), r=3.0, P0=np.eye(2))
    fit = fit_mle(u, z, start)
    p = fit.params
    assert fit.converged
    assert p.r == pytest.approx(TRUTH.r, rel=0.10)
    np.testing.assert_allclose(np.diag(p.Q), np.diag(TRUTH.Q), rtol=0.10)
    np.testing.assert_allclose(p.x0, TRUTH.x0, atol=0.3)
    # a maximum: at least as likely as the truth and the start
    assert fit.log_likelihood >= innovations_loglik(TRUTH, u, z)
    assert fit.log_likelihood > fit.start_log_likelihood


def test_pad_sequences_orders_by_trial_then_step() -> None:
    _u, z, ids = pad_sequences(["b", "a", "a", "a"], [2, 1, 2, 1], [1, 2, 1, 1], [1, 2, 3, 4], [10, 20, 30, 40])
    assert ids == ["a", "b"]
    np.testing.assert_array_equal(_u[0], [4, 2, 3])
    np.testing.assert_array_equal(z[0], [40, 20, 30])
    np.testing.assert_array_equal(z[1, :1], [10])
    assert np.isnan(z[1, 1:]).all()


def _write_csv(path: Path, u: np.ndarray, z: np.ndarray, steps_per_trial: int = 5) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["subject", "trial", "step", "bolts", "duration"])
        for b in range(u.shape[0]):
            for k in range(u.shape[1]):
                w.writerow([f"s{b:03d}", k // steps_per_trial + 1, k % steps_per_trial + 1, int(u[b, k]),
                            f"{max(z[b, k], 0.0):.6f}"])
    return path


def test_fit_cli_mle_writes_method_and_log_likelihood(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    u, z = _simulate(KalmanParams(x0=np.array([6.0, 2.0]), Q=TRUTH.Q, r=TRUTH.r, P0=TRUTH.P0), 20, 30, seed=2)
    data = _write_csv(tmp_path / "d.csv", u, z)
    assert main(["fit", str(data), "--out", str(tmp_path / "mle.json"), "--method", "mle"]) == 0
    assert main(["fit", str(data), "--out", str(tmp_path / "paper.json")]) == 0
    out = capsys.readouterr().out
    assert "maximum likelihood" in out
    mle = json.loads((tmp_path / "mle.json").read_text())
    paper = json.loads((tmp_path / "paper.json").read_text())
    assert mle["method"] == "mle" and paper["method"] == "paper"
    assert mle["log_likelihood"] > paper["log_likelihood"]  # the maximum beats the recipe on its own criterion
    KalmanParams.from_dict(mle)  # loads back as a timer's parameters
    assert main(["fit", str(data), "--out", str(tmp_path / "x.json"), "--method", "mle", "--p0", "1,1"]) == 2
    assert "--p0" in capsys.readouterr().err


def test_fit_table_refuses_unknown_method() -> None:
    with pytest.raises(InputError, match="method"):
        fit_table(["a"], [1], [1], [1.0], [1.0], method="em")


def test_timer_method_key() -> None:
    paper = scenario_from_dict({"human": {"noise_sd": 4.0}}).timer_params()
    mle = scenario_from_dict({"human": {"noise_sd": 4.0}, "timer": {"method": "mle"}}).timer_params()
    # the recipe's Q grows with the noise; the likelihood's drift stays small
    assert mle.Q[0, 0] < 0.1 * paper.Q[0, 0]
    with pytest.raises(InputError, match=r"timer\.method: has no effect"):
        scenario_from_dict({"timer": {"method": "mle", "x0": [1, 1], "Q": [[1, 0], [0, 1]], "r": 1.0}})


def test_mle_warns_when_the_noise_comes_out_zero(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    noiseless = KalmanParams(x0=np.array([6.0, 2.0]), Q=np.diag([0.5, 0.1]), r=1e-12, P0=TRUTH.P0)
    u, z = _simulate(noiseless, 6, 10, seed=3)
    data = _write_csv(tmp_path / "d.csv", u, z)
    assert main(["fit", str(data), "--out", str(tmp_path / "p.json"), "--method", "mle", "--burn", "0"]) == 0
    assert "r came out ≈ 0" in capsys.readouterr().err
    assert json.loads((tmp_path / "p.json").read_text())["optimizer"]["at_bound"] == ["r"]


def test_timer_burn_is_refused_where_it_changes_nothing() -> None:
    assert scenario_from_dict({"timer": {"method": "mle", "burn": 0}}).timer.burn == 0
    with pytest.raises(InputError, match=r'timer\.burn: has no effect with timer\.method = "paper"'):
        scenario_from_dict({"timer": {"burn": 0}})
    with pytest.raises(InputError, match=r"timer\.burn: has no effect with given parameters"):
        scenario_from_dict({"timer": {"burn": 0, "x0": [1, 1], "Q": [[1, 0], [0, 1]], "r": 1.0}})
    assert scenario_from_dict({"policy": "robust", "timer": {"burn": 0}}).timer.burn == 0  # its regimes' fit
