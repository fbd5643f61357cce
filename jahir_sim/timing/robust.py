"""The `robust` timer: the paper's state-space model with outlier steps and changes of strategy.

Every step k is in one of three regimes, independently, with probabilities π = (1 − p_o − p_c, p_o, p_c):

    normal    x_k = x_{k-1} + w,        w ~ N(0, Q)            z_k = H_k x_k + v,  v ~ N(0, r)
    outlier   x_k = x_{k-1} + w                                z_k = H_k x_k + v,  v ~ N(0, r + σ_o²)
    change    x_k = x_{k-1} + w + c,    c ~ N(0, P0)           z_k = H_k x_k + v,  v ~ N(0, r)

An outlier is one long step (a bolt falls) that says nothing about the person's line; a change is a
lasting jump of the line, with the covariance P0 of the subjects' starting lines around x0. x0, Q,
r and P0 are the maximum-likelihood fit of the Gaussian model on all steps (`timing.mle`, burn 0);
p_o, σ_o² and r are then fitted by maximum likelihood of this switching model on the same data
without each subject's first `timer.burn` steps (default 2, as for `timer.method = "mle"`), with x0,
Q, P0 held (`fit_robust`). The change hazard p_c cannot be fitted on data without changes
(the paper population's): `Scenario.robust_params` sets it to one change per session of the fitting
data, a priori. Nothing is set by hand per scenario (docs/model-and-timer.md, "The robust timer", has the evidence
for these choices).

The exact filter of a switching model keeps 3^k Gaussians; this one is the second-order
generalised pseudo-Bayes filter (GPB2): it keeps one Gaussian per regime of the *last* step (3 in
all) and merges by moment matching one step later, so a long step is judged outlier or change only
once the step after it has been seen. Its one-step-ahead predictive distribution is a mixture of
9 Gaussians (3 components × 3 regimes of the coming step); the policy plans with its mean and reports
its 5 % and 95 % quantiles (`q05`, `q95`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jahir_sim.errors import InputError
from jahir_sim.timing.kalman import KalmanParams
from jahir_sim.timing.special import ndtr

__all__ = ["RobustParams", "RobustTimer", "fit_robust", "mixture_quantile", "robust_loglik"]

FloatArray = NDArray[np.float64]
_LOG2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class RobustParams:
    """The Gaussian model (x0, Q, r, P0) and the regimes: p_outlier, outlier_var (σ_o², s²), p_change."""

    base: KalmanParams
    p_outlier: float
    outlier_var: float
    p_change: float

    def __post_init__(self) -> None:
        for name in ("p_outlier", "p_change"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 <= v < 0.5):
                raise InputError(f"{name}: must be a probability in [0, 0.5) (got {v})")
        if not (np.isfinite(self.outlier_var) and self.outlier_var >= 0):
            raise InputError(f"outlier_var: must be a finite number ≥ 0 (got {self.outlier_var})")

    def regimes(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """π (3,), the state noise of each regime (3, 2, 2) and the measurement variance (3,)."""
        b = self.base
        prior = np.array([1.0 - self.p_outlier - self.p_change, self.p_outlier, self.p_change])
        q = np.stack([b.Q, b.Q, b.Q + b.p0])
        r = np.array([b.r, b.r + self.outlier_var, b.r])
        return prior, q, r

    def to_dict(self) -> dict[str, Any]:
        return {**self.base.to_dict(), "p_outlier": self.p_outlier, "outlier_var": self.outlier_var,
                "p_change": self.p_change}


class RobustTimer:
    """GPB2 filter of the switching model for B sequences; `forecast` then `update`, once per step."""

    def __init__(self, params: RobustParams, batch: int = 1) -> None:
        self.params = params
        self.prior, self.q, self.r = params.regimes()
        b = params.base
        self.w: FloatArray = np.tile(np.array([1.0, 0.0, 0.0]), (batch, 1))  # (B, 3) last step's regime
        self.x: FloatArray = np.tile(b.x0, (batch, 3, 1))  # (B, 3, 2)
        self.P: FloatArray = np.tile(b.p0, (batch, 3, 1, 1))  # (B, 3, 2, 2)

    @property
    def batch(self) -> int:
        return int(self.w.shape[0])

    def _branches(self, u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Per (component j, regime i): weight w_j π_i (B, 3, 3), mean H x_j (B, 3), H P_ji Hᵀ and s_ji (B, 3, 3)."""
        h = np.stack([np.ones_like(u), u], axis=-1)  # (B, 2)
        p = self.P[:, :, None, :, :] + self.q[None, None, :, :, :]  # (B, j, i, 2, 2)
        hph = np.einsum("bk,bjikl,bl->bji", h, p, h)
        hph = np.maximum(hph, 0.0)
        s = hph + self.r[None, None, :]
        mean = np.einsum("bjk,bk->bj", self.x, h)
        weight = self.w[:, :, None] * self.prior[None, None, :]
        return weight, mean, hph, s

    def forecast(self, bolts: ArrayLike) -> dict[str, FloatArray]:
        """The coming step's predictive mixture: mean, σ (spread of the line's mean), σ_total, q05, q95."""
        u = np.broadcast_to(np.asarray(bolts, dtype=np.float64), (self.batch,))
        weight, mean, hph, s = self._branches(u)
        m = np.broadcast_to(mean[:, :, None], s.shape)
        z_hat = np.einsum("bji,bji->b", weight, m)
        spread = np.einsum("bji,bji->b", weight, (m - z_hat[:, None, None]) ** 2)
        sigma = np.sqrt(np.maximum(np.einsum("bji,bji->b", weight, hph) + spread, 0.0))
        sigma_total = np.sqrt(np.maximum(np.einsum("bji,bji->b", weight, s) + spread, 0.0))
        flat = (weight.reshape(self.batch, -1), m.reshape(self.batch, -1), np.sqrt(s).reshape(self.batch, -1))
        return {
            "predicted": z_hat,
            "sigma": sigma,
            "sigma_total": sigma_total,
            "q05": mixture_quantile(0.05, *flat),
            "q95": mixture_quantile(0.95, *flat),
        }

    def update(self, bolts: ArrayLike, durations: ArrayLike) -> FloatArray:
        """Advance one step with the measured durations (NaN = no measurement); returns each sequence's
        log predictive density of its measurement (0 where none), the filter's log-likelihood term."""
        u = np.broadcast_to(np.asarray(bolts, dtype=np.float64), (self.batch,))
        z = np.broadcast_to(np.asarray(durations, dtype=np.float64), (self.batch,))
        seen = np.isfinite(z)
        u = np.where(seen, u, 0.0)
        weight, mean, _, s = self._branches(u)
        h = np.stack([np.ones_like(u), u], axis=-1)
        p = self.P[:, :, None, :, :] + self.q[None, None, :, :, :]  # (B, j, i, 2, 2)
        y = np.where(seen, z, 0.0)[:, None, None] - mean[:, :, None]  # (B, j, i)
        log_lik = -0.5 * (_LOG2PI + np.log(s) + y * y / s)
        log_w = np.log(np.maximum(weight, 1e-300)) + log_lik
        top = log_w.max(axis=(1, 2), keepdims=True)
        joint = np.exp(log_w - top) * (weight > 0)
        total = joint.sum(axis=(1, 2))
        log_pred = np.where(seen, np.log(total) + top[:, 0, 0], 0.0)
        joint = np.where(seen[:, None, None], joint / total[:, None, None], weight)
        ph = np.einsum("bjikl,bl->bjik", p, h)  # P Hᵀ (B, j, i, 2)
        gain = ph / s[..., None]
        gain = np.where(seen[:, None, None, None], gain, 0.0)
        x_post = self.x[:, :, None, :] + gain * y[..., None]  # (B, j, i, 2)
        p_post = p - gain[..., :, None] * ph[..., None, :]
        # merge over j (last step's regime) for each regime i of this step
        w_i = joint.sum(axis=1)  # (B, i)
        safe = np.maximum(w_i, 1e-300)
        x_i = np.einsum("bji,bjik->bik", joint, x_post) / safe[..., None]
        d = x_post - x_i[:, None, :, :]
        p_i = (np.einsum("bji,bjikl->bikl", joint, p_post)
               + np.einsum("bji,bjik,bjil->bikl", joint, d, d)) / safe[..., None, None]
        self.w = w_i / w_i.sum(axis=1, keepdims=True)
        self.x = x_i
        self.P = 0.5 * (p_i + np.swapaxes(p_i, -1, -2))
        return np.asarray(log_pred, dtype=np.float64)


def mixture_quantile(q: float, weight: FloatArray, mean: FloatArray, sd: FloatArray, iters: int = 60) -> FloatArray:
    """The q-quantile of B Gaussian mixtures ((B, M) weights, means, sds) by bisection on the CDF."""
    wsum = weight.sum(axis=1, keepdims=True)
    w = weight / wsum
    sd = np.maximum(sd, 1e-12)
    lo = np.min(mean - 10.0 * sd, axis=1)
    hi = np.max(mean + 10.0 * sd, axis=1)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        cdf = np.sum(w * ndtr((mid[:, None] - mean) / sd), axis=1)
        below = cdf < q
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    return np.asarray(0.5 * (lo + hi), dtype=np.float64)


def robust_loglik(params: RobustParams, bolts: ArrayLike, durations: ArrayLike, burn: int = 0) -> float:
    """The GPB2 filter's log-likelihood of (B, K) sequences (NaN = no step): Σ log p(z_k | z_<k),
    without each sequence's first `burn` terms (the filter still runs over them)."""
    u = np.atleast_2d(np.asarray(bolts, dtype=np.float64))
    z = np.atleast_2d(np.asarray(durations, dtype=np.float64))
    timer = RobustTimer(params, batch=u.shape[0])
    total = 0.0
    for k in range(u.shape[1]):
        term = float(timer.update(u[:, k], z[:, k]).sum())
        if k >= burn:
            total += term
    return total


def fit_robust(
    base: KalmanParams, bolts: ArrayLike, durations: ArrayLike, p_change: float | None = None, burn: int = 0
) -> tuple[RobustParams, float]:
    """p_outlier, outlier_var and r (and p_change unless given) by maximum likelihood of the switching
    model without each subject's first `burn` steps (Nelder–Mead on logits and log variances; start
    1 %, 10 r, the Gaussian r), with x0, Q and P0 of `base` held fixed. Returns the parameters and the
    log-likelihood reached."""
    from dataclasses import replace

    from scipy.optimize import minimize

    u = np.atleast_2d(np.asarray(bolts, dtype=np.float64))
    z = np.atleast_2d(np.asarray(durations, dtype=np.float64))

    def unpack(theta: FloatArray) -> RobustParams:
        # logits bounded so each probability stays in (0, 0.45]; variances in [0.01 r, 1e4 r]
        p_o = 0.45 / (1.0 + np.exp(-np.clip(theta[0], -30, 30)))
        var = base.r * np.exp(np.clip(theta[1], np.log(0.01), np.log(1e4)))
        r = base.r * np.exp(np.clip(theta[2], np.log(0.01), np.log(100.0)))
        p_c = p_change if p_change is not None else 0.45 / (1.0 + np.exp(-np.clip(theta[3], -30, 30)))
        return RobustParams(replace(base, r=float(r)), float(p_o), float(var), float(p_c))

    def cost(theta: FloatArray) -> float:
        value = robust_loglik(unpack(theta), u, z, burn)
        return -value if np.isfinite(value) else 1e300

    logit = float(np.log(0.01 / 0.44))
    start = np.array([logit, np.log(10.0), 0.0] + ([] if p_change is not None else [logit]))
    res = minimize(cost, start, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-3, "maxiter": 600})
    params = unpack(np.asarray(res.x, dtype=np.float64))
    return params, robust_loglik(params, u, z, burn)
