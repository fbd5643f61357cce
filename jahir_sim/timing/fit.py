"""x0, Q and r from recorded durations, by the paper's recipe (section 3).

- x0: ordinary least squares of duration on bolts over all rows (pooled).
- Q:  diag(median over subjects of the sample variance, over that subject's trials, of the
      per-trial OLS offset and slope). Trials with fewer than 2 distinct bolt counts cannot be
      regressed and are skipped; subjects with fewer than 2 usable trials are left out of Q.
- r:  median over subjects of the sample variance of that subject's OLS residuals.
Sample variances use N − 1 (MATLAB's `var`). P0 defaults to Q.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jahir_sim.errors import InputError
from jahir_sim.timing.kalman import KalmanParams

__all__ = ["FitResult", "fit_params", "ols"]

FloatArray = NDArray[np.float64]


def ols(bolts: ArrayLike, durations: ArrayLike) -> FloatArray:
    """[offset, slope] of the least-squares line duration = offset + slope · bolts."""
    u = np.asarray(bolts, dtype=np.float64)
    z = np.asarray(durations, dtype=np.float64)
    design = np.column_stack([np.ones_like(u), u])
    coef, *_ = np.linalg.lstsq(design, z, rcond=None)
    return np.asarray(coef, dtype=np.float64)


@dataclass
class FitResult:
    params: KalmanParams
    skipped_trials: list[dict[str, Any]] = field(default_factory=list)
    skipped_subjects: list[dict[str, Any]] = field(default_factory=list)

    @property
    def warnings(self) -> list[str]:
        out = [
            f"subject {t['subject']} trial {t['trial']}: skipped ({t['reason']})" for t in self.skipped_trials
        ]
        out += [f"subject {s['subject']}: left out of Q ({s['reason']})" for s in self.skipped_subjects]
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.params.to_dict(),
            "skipped_trials": self.skipped_trials,
            "skipped_subjects": self.skipped_subjects,
        }


def fit_params(
    subject: ArrayLike,
    trial: ArrayLike,
    bolts: ArrayLike,
    durations: ArrayLike,
    P0: ArrayLike | None = None,
) -> FitResult:
    """Fit the timer's parameters from rows (subject, trial, bolts, duration), any order."""
    subj = np.asarray(subject).astype(str)
    tri = np.asarray(trial)
    u = np.asarray(bolts, dtype=np.float64)
    z = np.asarray(durations, dtype=np.float64)
    if not (len(subj) == len(tri) == len(u) == len(z)):
        raise ValueError("subject, trial, bolts and durations must have the same length")
    if len(np.unique(u)) < 2:
        raise InputError("the data need at least 2 distinct bolt counts to fit a line")

    x0 = ols(u, z)
    skipped_trials: list[dict[str, Any]] = []
    skipped_subjects: list[dict[str, Any]] = []
    var_offset: list[float] = []
    var_slope: list[float] = []
    var_resid: list[float] = []
    for s in _unique_in_order(subj):
        rows = subj == s
        us, zs, ts = u[rows], z[rows], tri[rows]
        if len(np.unique(us)) >= 2 and len(us) >= 3:
            resid = zs - (ols(us, zs) @ np.vstack([np.ones_like(us), us]))
            var_resid.append(float(np.var(resid, ddof=1)))
        per_trial: list[FloatArray] = []
        for t in _unique_in_order(ts):
            in_trial = ts == t
            n_distinct = len(np.unique(us[in_trial]))
            if n_distinct < 2:
                skipped_trials.append(
                    {"subject": str(s), "trial": _py(t), "reason": f"{n_distinct} distinct bolt count(s), need 2"}
                )
                continue
            per_trial.append(ols(us[in_trial], zs[in_trial]))
        if len(per_trial) < 2:
            skipped_subjects.append(
                {"subject": str(s), "reason": f"{len(per_trial)} usable trial(s), need 2 for a variance"}
            )
            continue
        coefs = np.array(per_trial)
        var_offset.append(float(np.var(coefs[:, 0], ddof=1)))
        var_slope.append(float(np.var(coefs[:, 1], ddof=1)))
    if not var_offset:
        raise InputError("no subject has 2 trials with ≥ 2 distinct bolt counts each: Q cannot be estimated")
    if not var_resid:
        raise InputError("no subject has ≥ 3 rows with ≥ 2 distinct bolt counts: r cannot be estimated")
    q = np.diag([float(np.median(var_offset)), float(np.median(var_slope))])
    params = KalmanParams(x0=x0, Q=q, r=float(np.median(var_resid)), P0=None if P0 is None else np.asarray(P0))
    return FitResult(params, skipped_trials, skipped_subjects)


def _unique_in_order(a: NDArray[Any]) -> list[Any]:
    _, idx = np.unique(a, return_index=True)
    return [a[i] for i in sorted(idx)]


def _py(v: Any) -> Any:
    return v.item() if hasattr(v, "item") else v
