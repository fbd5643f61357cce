"""x0, Q and r from recorded durations, by the paper's recipe (section 3).

- x0: ordinary least squares of duration on bolts over all rows (pooled).
- Q:  diag(median over subjects of the sample variance, over that subject's trials, of the
      per-trial OLS offset and slope); Q_ij = 0 for i ≠ j. Trials with fewer than 2 distinct bolt
      counts cannot be regressed and are skipped (for Q only: their rows still count for x0 and r);
      subjects with fewer than 2 usable trials are left out of Q's median.
- r:  median over subjects of the sample variance of that subject's OLS residuals (one line per
      subject over all its rows). A subject with fewer than 3 rows has no residual degrees of
      freedom (its residuals are all 0) and is left out of r's median.
Sample variances use N − 1 (MATLAB's `var`); medians of an even count average the middle two
(MATLAB's `median`). P0 defaults to Q. Everything skipped is reported, never dropped silently.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jahir_sim.dataset import group_rows
from jahir_sim.errors import InputError
from jahir_sim.timing.kalman import KalmanParams

__all__ = ["FIT_METHODS", "FitResult", "fit_params", "fit_table", "ols"]

#: `fit --method` / `timer.method`: the paper's recipe, or maximum likelihood (`timing.mle`).
FIT_METHODS: tuple[str, ...] = ("paper", "mle")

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
    """The fitted parameters and what the recipe had to leave out.

    Attributes:
        params: x0, Q, r, P0.
        skipped_trials: `{"subject", "trial", "reason"}` for each trial left out of Q's per-trial fits.
        skipped_subjects: `{"subject", "left_out_of": "Q" | "r", "reason"}` for each subject left out
            of a median.
        n_rows: rows used for x0.
        subjects_in_Q, subjects_in_r: the subjects each median was taken over.
    """

    params: KalmanParams
    skipped_trials: list[dict[str, Any]] = field(default_factory=list)
    skipped_subjects: list[dict[str, Any]] = field(default_factory=list)
    n_rows: int = 0
    subjects_in_Q: list[str] = field(default_factory=list)
    subjects_in_r: list[str] = field(default_factory=list)
    method: str = "paper"
    log_likelihood: float | None = None
    optimizer: dict[str, Any] = field(default_factory=dict)

    @property
    def warnings(self) -> list[str]:
        """One human-readable line per skipped trial and per subject left out of a median."""
        out = [f"subject {t['subject']} trial {t['trial']}: skipped for Q ({t['reason']})" for t in self.skipped_trials]
        out += [
            f"subject {s['subject']}: left out of {s.get('left_out_of', 'Q')}'s median ({s['reason']})"
            for s in self.skipped_subjects
        ]
        return out

    def to_dict(self) -> dict[str, Any]:
        """params.json's content: x0, Q, r, P0, then what was skipped and what was used."""
        return {
            **self.params.to_dict(),
            "skipped_trials": self.skipped_trials,
            "skipped_subjects": self.skipped_subjects,
            "n_rows": self.n_rows,
            "subjects_in_Q": self.subjects_in_Q,
            "subjects_in_r": self.subjects_in_r,
            "method": self.method,
            "log_likelihood": self.log_likelihood,
            **({"optimizer": self.optimizer} if self.optimizer else {}),
        }


def fit_params(
    subject: ArrayLike,
    trial: ArrayLike,
    bolts: ArrayLike,
    durations: ArrayLike,
    P0: ArrayLike | None = None,
) -> FitResult:
    """Fit the timer's parameters from rows (subject, trial, bolts, duration), in any order.

    Args:
        subject, trial: per-row ids (any hashable values; compared as given).
        bolts, durations: per-row complexity u and duration z (finite).
        P0: the filter's initial covariance; defaults to the fitted Q.

    Returns:
        The parameters and the skipped trials/subjects (see the module docstring).

    Raises:
        ValueError: the arrays differ in length or hold non-finite numbers (a programming error:
            `read_csv` refuses such files).
        InputError: the data cannot give the parameters (fewer than 2 distinct bolt counts
            overall, no subject with 2 usable trials, no subject with ≥ 3 rows, or r = 0).
    """
    subj = np.asarray(subject).astype(str)
    tri = np.asarray(trial)
    u = np.asarray(bolts, dtype=np.float64)
    z = np.asarray(durations, dtype=np.float64)
    if not (len(subj) == len(tri) == len(u) == len(z)):
        raise ValueError("subject, trial, bolts and durations must have the same length")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(z))):
        raise ValueError("bolts and durations must be finite")
    if len(np.unique(u)) < 2:
        raise InputError(
            f"all {len(u)} rows have the same bolt count; the data need at least 2 distinct bolt counts to fit a line"
        )

    x0 = ols(u, z)
    skipped_trials: list[dict[str, Any]] = []
    skipped_subjects: list[dict[str, Any]] = []
    var_offset: list[float] = []
    var_slope: list[float] = []
    var_resid: list[float] = []
    in_q: list[str] = []
    in_r: list[str] = []
    subject_ids, subject_rows = group_rows(subj)  # one sort of all rows: linear in the subjects
    for s, rows in zip(subject_ids, subject_rows, strict=True):
        us, zs, ts = u[rows], z[rows], tri[rows]
        if len(np.unique(us)) >= 2 and len(us) >= 3:
            coef = ols(us, zs)
            resid = zs - (coef[0] + coef[1] * us)
            var_resid.append(float(np.var(resid, ddof=1)))
            in_r.append(str(s))
        else:
            reason = (
                f"{len(us)} row(s): a line through 2 points leaves no residual"
                if len(us) < 3
                else "only 1 distinct bolt count"
            )
            skipped_subjects.append({"subject": str(s), "left_out_of": "r", "reason": reason})
        per_trial: list[FloatArray] = []
        for t, in_trial in zip(*group_rows(ts), strict=True):
            distinct = np.unique(us[in_trial])
            if len(distinct) < 2:
                skipped_trials.append(
                    {
                        "subject": str(s),
                        "trial": _py(t),
                        "reason": f"only 1 distinct bolt count ({_fmt(distinct[0])}) in its "
                        f"{len(in_trial)} row(s); a per-trial line needs 2",
                    }
                )
                continue
            per_trial.append(ols(us[in_trial], zs[in_trial]))
        if len(per_trial) < 2:
            skipped_subjects.append(
                {
                    "subject": str(s),
                    "left_out_of": "Q",
                    "reason": f"{len(per_trial)} usable trial(s), a variance over trials needs 2",
                }
            )
            continue
        coefs = np.array(per_trial)
        var_offset.append(float(np.var(coefs[:, 0], ddof=1)))
        var_slope.append(float(np.var(coefs[:, 1], ddof=1)))
        in_q.append(str(s))
    if not var_offset:
        raise InputError(
            "no subject has 2 trials with ≥ 2 distinct bolt counts each, so Q cannot be estimated; "
            "record more trials per subject with varied bolt counts"
        )
    if not var_resid:
        raise InputError(
            "no subject has ≥ 3 rows with ≥ 2 distinct bolt counts, so r cannot be estimated; record more steps"
        )
    r = float(np.median(var_resid))
    if r <= (1e-9 * float(np.max(np.abs(z)))) ** 2:  # residual spread at rounding level: r is 0
        raise InputError(
            f"the subjects' durations lie exactly on their lines (median residual variance r = {r:.3g}); "
            "the filter needs r > 0, so these cannot be measured durations"
        )
    q = np.diag([float(np.median(var_offset)), float(np.median(var_slope))])
    params = KalmanParams(x0=x0, Q=q, r=r, P0=None if P0 is None else np.asarray(P0, dtype=np.float64))
    return FitResult(params, skipped_trials, skipped_subjects, len(u), in_q, in_r)


def fit_table(
    subject: ArrayLike,
    trial: ArrayLike,
    step: ArrayLike,
    bolts: ArrayLike,
    durations: ArrayLike,
    method: str = "paper",
    P0: ArrayLike | None = None,
    burn: int = 2,
) -> FitResult:
    """`fit_params` by `method`, with the log-likelihood of the result over all steps
    (`timing.mle.innovations_loglik`, each subject's rows in (trial, step) order) recorded in both cases.

    `method = "mle"`: maximum likelihood of x0, Q (diagonal), r and P0 (`timing.mle.fit_mle`), started
    from the paper's recipe with P0 = the covariance of the subjects' own OLS lines; `P0` given fixes
    nothing there (it is estimated) and is refused; `burn`: each subject's first steps left out of the
    maximised sum (`timing.mle`). The recipe's skipped trials/subjects are kept in the result for
    reference (they concern the start only).
    """
    from jahir_sim.timing.mle import fit_mle, innovations_loglik, pad_sequences

    if method not in FIT_METHODS:
        raise InputError(f"method: must be one of {', '.join(FIT_METHODS)} (got {method!r})")
    if method == "mle" and P0 is not None:
        raise InputError('P0: maximum likelihood estimates P0; drop P0 or use method "paper"')
    recipe = fit_params(subject, trial, bolts, durations, P0=P0)
    ub, zb, _ = pad_sequences(subject, trial, step, bolts, durations)
    if method == "paper":
        recipe.log_likelihood = innovations_loglik(recipe.params, ub, zb)
        return recipe
    lines = [ols(ub[b][np.isfinite(zb[b])], zb[b][np.isfinite(zb[b])]) for b in range(ub.shape[0])
             if len(np.unique(ub[b][np.isfinite(zb[b])])) >= 2]
    spread = np.cov(np.array(lines).T) if len(lines) >= 3 else recipe.params.Q
    start = KalmanParams(x0=recipe.params.x0, Q=recipe.params.Q, r=recipe.params.r, P0=spread)
    fit = fit_mle(ub, zb, start, burn=burn)
    recipe.params = fit.params
    recipe.method = "mle"
    recipe.log_likelihood = innovations_loglik(fit.params, ub, zb)
    recipe.optimizer = {
        "burn": burn,
        "maximised": f"log-likelihood without each subject's first {burn} step(s)",
        "maximised_log_likelihood": fit.log_likelihood,
        "converged": fit.converged,
        "at_bound": fit.at_bound,
        "iterations": fit.iterations,
        "start": "paper recipe, P0 = covariance of the subjects' OLS lines",
        "start_maximised_log_likelihood": fit.start_log_likelihood,
    }
    return recipe


def _py(v: Any) -> Any:
    return v.item() if hasattr(v, "item") else v


def _fmt(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))
