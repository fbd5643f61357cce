"""x0, Q, r and P0 by maximum likelihood of the timer's own state-space model (`fit --method mle`).

The model is the filter's (`timing.kalman`): for each subject, x_1 ~ N(x0, P0 + Q) (the filter's
first time update included), x_k = x_{k-1} + w, cov(w) = Q = diag(q_offset, q_slope), and
z_k = [1, u_k] x_k + v, var(v) = r; subjects are independent and share the parameters. P0 is the
spread of the subjects' own lines around the population's x0 (full 2×2: offset and slope may be
correlated across people); Q is how much one person's line drifts from step to step; r the
step-to-step noise. The log-likelihood is the exact one of the innovations (the prediction-error
decomposition):

    log L = Σ_subjects Σ_k  −½ (log 2π s_k + y_k² / s_k),   y_k = z_k − ẑ_k,  s_k = σ_total,k²

The likelihood is computed by statsmodels' state-space machinery (`MLEModel`, its Kalman filter
with the time-varying H_k = [1, u_k]): the subjects are laid end to end as ONE series whose
transition restarts at every subject boundary (T = 0, intercept x0, state noise P0 + Q there),
which is the same likelihood as the subjects filtered separately. `innovations_loglik` computes it
with this project's own filter (`run_filter`); the tests check that the two agree. scipy's L-BFGS-B
maximises it.

`burn` (`fit --burn`, `timer.burn`; default 2, the paper's adaptation steps; 0 = the full
likelihood) leaves each subject's first `burn` terms out of the sum: the likelihood of the later
steps *given* the first ones (the filter still runs over them). The paper's population has a
strong learning effect over the first steps of a session, which the random-walk model describes
badly; the full likelihood then trades the later steps' forecasts for those first steps. Measured
on the paper population (docs/model-and-timer.md, "Fitting by maximum likelihood"), burn 2 predicts steps 3–30
better than burn 0 at every noise level, and better than the paper's recipe.

Parameters are optimised unconstrained: x0 as is, log q_offset, log q_slope, log r, and P0 by its
Cholesky factor with log-diagonal. The start is the paper's recipe (x0, Q, r) with P0 = the
spread of the subjects' own least-squares lines.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jahir_sim.errors import InputError
from jahir_sim.timing.kalman import KalmanParams, run_filter

__all__ = ["MleFit", "fit_mle", "innovations_loglik", "pad_sequences"]

FloatArray = NDArray[np.float64]

# log-variances are kept inside [log(1e-10 · scale²), log(1e4 · scale²)] (scale = sd of the
# durations): a drift variance that the data cannot tell from 0 ends at the floor, not at −inf.
_LOG_LO, _LOG_HI = np.log(1e-10), np.log(1e4)
_N_PARAMS = 8  # x0 (2), diag Q (2), r, P0 (3)


def pad_sequences(
    subject: ArrayLike, trial: ArrayLike, step: ArrayLike, bolts: ArrayLike, durations: ArrayLike
) -> tuple[FloatArray, FloatArray, list[str]]:
    """Rows → (B, K) bolts and durations, one row per subject (sorted ids), steps in (trial, step)
    order, shorter sequences padded with NaN; and the sorted subject ids."""
    subj = np.asarray(subject).astype(str)
    tri = np.asarray(trial, dtype=np.float64)
    stp = np.asarray(step, dtype=np.float64)
    u = np.asarray(bolts, dtype=np.float64)
    z = np.asarray(durations, dtype=np.float64)
    ids = sorted(set(subj.tolist()))
    orders = []
    for s in ids:
        rows = np.flatnonzero(subj == s)
        orders.append(rows[np.lexsort((stp[rows], tri[rows]))])
    n_steps = max((len(o) for o in orders), default=0)
    ub = np.full((len(ids), n_steps), np.nan)
    zb = np.full((len(ids), n_steps), np.nan)
    for b, rows in enumerate(orders):
        ub[b, : len(rows)] = u[rows]
        zb[b, : len(rows)] = z[rows]
    return ub, zb, ids


def innovations_loglik(params: KalmanParams, bolts: ArrayLike, durations: ArrayLike, burn: int = 0) -> float:
    """The exact Gaussian log-likelihood of (B, K) sequences under the filter's model (NaN = no step),
    without each sequence's first `burn` terms (the filter still runs over them)."""
    z = np.atleast_2d(np.asarray(durations, dtype=np.float64))
    out = run_filter(params, np.atleast_2d(np.asarray(bolts, dtype=np.float64)), z)
    seen = np.isfinite(z)
    seen[:, :burn] = False
    s = out.sigma_total[seen] ** 2
    y = z[seen] - out.predicted[seen]
    return float(-0.5 * np.sum(np.log(2.0 * np.pi * s) + y * y / s))


def _unpack(theta: FloatArray) -> KalmanParams:
    x0 = theta[0:2]
    q = np.diag(np.exp(theta[2:4]))
    r = float(np.exp(theta[4]))
    chol = np.array([[np.exp(theta[5]), 0.0], [theta[6], np.exp(theta[7])]])
    return KalmanParams(x0=x0, Q=q, r=r, P0=chol @ chol.T)


def _pack(params: KalmanParams, scale: float) -> FloatArray:
    floor = 1e-8 * scale * scale
    p0 = params.p0 + floor * np.eye(2)
    chol = np.linalg.cholesky(p0)
    return np.array(
        [
            params.x0[0],
            params.x0[1],
            np.log(max(params.Q[0, 0], floor)),
            np.log(max(params.Q[1, 1], floor)),
            np.log(params.r),
            np.log(chol[0, 0]),
            chol[1, 0],
            np.log(chol[1, 1]),
        ]
    )


def _panel_model(u: FloatArray, z: FloatArray, start: FloatArray, scale: float) -> Any:
    """statsmodels MLEModel of the subjects laid end to end (see the module docstring)."""
    from statsmodels.tsa.statespace.mlemodel import MLEModel

    seen = np.isfinite(z)
    lengths = seen.sum(axis=1)
    flat_z = z[seen]  # row-major: subject after subject, each in step order (padding is at the end)
    flat_u = u[seen]
    n = flat_z.size
    ends = np.cumsum(lengths)[:-1] - 1  # last step of every subject but the last: α_{t+1} restarts
    log_lo, log_hi = _LOG_LO + 2 * np.log(scale), _LOG_HI + 2 * np.log(scale)

    class PanelTimerModel(MLEModel):
        def __init__(self) -> None:
            super().__init__(flat_z, k_states=2, k_posdef=2)
            self["design"] = np.stack([np.ones(n), flat_u])[None, :, :]
            self["selection"] = np.eye(2)
            transition = np.repeat(np.eye(2)[:, :, None], n, axis=2)
            transition[:, :, ends] = 0.0
            self["transition"] = transition
            self.ssm.initialize_known(np.zeros(2), np.eye(2))

        @property
        def start_params(self) -> FloatArray:
            return start

        @property
        def param_names(self) -> list[str]:
            return ["x0_offset", "x0_slope", "log_q_offset", "log_q_slope", "log_r", "log_L11", "L21", "log_L22"]

        def transform_params(self, unconstrained: FloatArray) -> FloatArray:
            out = np.array(unconstrained, dtype=np.float64, copy=True)
            out[[2, 3, 4]] = np.clip(out[[2, 3, 4]], log_lo, log_hi)
            out[[5, 7]] = np.clip(out[[5, 7]], 0.5 * log_lo, 0.5 * log_hi)
            return out

        def untransform_params(self, constrained: FloatArray) -> FloatArray:
            return np.asarray(constrained, dtype=np.float64)

        def update(self, params: FloatArray, **kwargs: Any) -> None:
            params = super().update(params, **kwargs)
            p = _unpack(np.asarray(params, dtype=np.float64))
            self["obs_cov"] = np.array([[p.r]])
            state_cov = np.repeat(p.Q[:, :, None], n, axis=2)
            state_cov[:, :, ends] = (p.p0 + p.Q)[:, :, None]
            self["state_cov"] = state_cov
            intercept = np.zeros((2, n))
            intercept[:, ends] = p.x0[:, None]
            self["state_intercept"] = intercept
            self.ssm.initialize_known(p.x0, p.p0 + p.Q)

    return PanelTimerModel()


class MleFit:
    """The maximum-likelihood parameters, the log-likelihood reached and the optimiser's report."""

    def __init__(self, params: KalmanParams, log_likelihood: float, converged: bool, iterations: int,
                 start_log_likelihood: float, burn: int = 0, at_bound: list[str] | None = None) -> None:
        self.params = params
        self.at_bound = at_bound or []  # ["r"] when the noise variance came out ≈ 0 (too few data?)
        self.log_likelihood = log_likelihood
        self.burn = burn
        self.converged = converged
        self.iterations = iterations
        self.start_log_likelihood = start_log_likelihood


def fit_mle(bolts: ArrayLike, durations: ArrayLike, start: KalmanParams, burn: int = 0, maxiter: int = 1000) -> MleFit:
    """Maximise the log-likelihood (without each subject's first `burn` terms) of (B, K) padded
    sequences from `start` (usually the paper's recipe).

    Raises:
        InputError: fewer than 2 subjects or fewer than 3 steps after the burn in all, or the
            optimiser found no finite likelihood.
    """
    from scipy.optimize import minimize

    u = np.atleast_2d(np.asarray(bolts, dtype=np.float64))
    z = np.atleast_2d(np.asarray(durations, dtype=np.float64))
    seen = np.isfinite(z)
    counted = seen.copy()
    counted[:, :burn] = False
    if u.shape[0] < 2 or counted.sum() <= 2 * _N_PARAMS:
        raise InputError(
            f"maximum likelihood of {_N_PARAMS} parameters needs ≥ 2 subjects and more than {2 * _N_PARAMS} steps "
            f"after the first {burn} of each (got {u.shape[0]} subject(s), {int(counted.sum())} step(s)); "
            'use method "paper" or record more'
        )
    scale = float(np.std(z[seen])) or 1.0
    theta0 = _pack(start, scale)
    model = _panel_model(u, z, theta0, scale)
    mask = counted[seen]  # the flat series' terms that count (row-major, as laid out)

    def cost(theta: FloatArray) -> float:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            value = float(np.sum(model.loglikeobs(model.transform_params(theta))[mask]))
        return -value if np.isfinite(value) else 1e300

    res = minimize(cost, theta0, method="L-BFGS-B", options={"maxiter": maxiter})
    theta = model.transform_params(np.asarray(res.x, dtype=np.float64))
    params = _unpack(theta)
    at_bound = ["r"] if theta[4] < np.log(1e-6) + 2 * np.log(scale) else []  # r ≈ 0: noise-free durations?
    llf = innovations_loglik(params, u, z, burn)
    if not np.isfinite(llf):
        raise InputError('maximum likelihood found no finite log-likelihood; use method "paper"')
    return MleFit(
        params=params,
        log_likelihood=llf,
        converged=bool(res.success),
        iterations=int(res.nit),
        start_log_likelihood=innovations_loglik(_unpack(theta0), u, z, burn),
        burn=burn,
        at_bound=at_bound,
    )
