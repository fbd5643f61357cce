"""A population preset estimated from measured durations (`jahir-sim fit-population`).

The generator's model of a subject (`human.durations`): step k of the session (trials one after
another) with u bolts takes z_k = a + b·u_k + L·exp(−(k−1)/τ) + σ·ε_k (+ rare disturbances).
Estimated, in this order:

1. τ (`learning_decay`, shared by all subjects): the value on a log grid of 0.5–30 steps (refined by
   a bounded scalar search) minimising the summed residual squares of the per-subject fits of step 2.
2. per subject: least squares of z on [1, u_k, exp(−(k−1)/τ)] → (a_s, b_s, L_s) and the residual
   sd σ_s; rows with a residual beyond 4 robust sds (median absolute deviation), the disturbances,
   are left out and the fit repeated once.
3. the population: means of a_s, b_s; noise_sd = mean of σ_s; learning_amplitude = mean of L_s.
   The spreads are those of the subjects' true values, so the fits' own estimation noise is taken
   out (method of moments): cov(a, b) = sample covariance of (a_s, b_s) − mean of the fits'
   covariances; L's log-spread from var(L) = sample variance − mean fit variance (a lognormal of
   mean m has var m²(e^{s²} − 1)); σ's log-spread from var(log σ_s) − 1/(2·dof) (the sampling
   variance of a log sd). A variance that comes out ≤ 0 is reported as spread 0.
4. bolt_min, bolt_max: the smallest and largest bolt counts in the data. Not estimated (too rare in
   a study of this size, or not identifiable from it), and so taken from `--base` (default the
   shipped `paper` preset) and listed in the preset's `calibration.not_estimated`: the disturbance
   and strategy-change keys and min_duration.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from jahir_sim.dataset import DurationTable
from jahir_sim.errors import InputError

__all__ = ["NOT_ESTIMATED", "fit_population"]

FloatArray = NDArray[np.float64]
NOT_ESTIMATED: tuple[str, ...] = (
    "disturbance_rate", "disturbance_median", "disturbance_sigma",
    "strategy_change_rate", "strategy_offset_sd", "strategy_slope_sd", "min_duration",
)  # fmt: skip


def _sequences(table: DurationTable) -> list[tuple[str, FloatArray, FloatArray]]:
    out = []
    for s in table.subjects():
        rows = table.sequence_order(s)
        out.append((s, table.bolts[rows].astype(np.float64), table.duration[rows].astype(np.float64)))
    return out


def _subject_fit(u: FloatArray, z: FloatArray, tau: float) -> tuple[FloatArray, FloatArray, float, int, float]:
    """(a, b, L), their covariance, σ, residual dof and residual sum of squares (disturbances left out)."""
    k = np.arange(len(u), dtype=np.float64)
    design = np.column_stack([np.ones_like(u), u, np.exp(-k / tau)])
    keep = np.ones(len(u), dtype=bool)
    for _ in range(2):
        coef, *_ = np.linalg.lstsq(design[keep], z[keep], rcond=None)
        resid = z - design @ coef
        mad = 1.4826 * float(np.median(np.abs(resid[keep] - np.median(resid[keep]))))
        new_keep = np.abs(resid) <= 4.0 * max(mad, 1e-9)
        if new_keep.sum() < 6 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    coef, *_ = np.linalg.lstsq(design[keep], z[keep], rcond=None)
    resid = z[keep] - design[keep] @ coef
    dof = int(keep.sum()) - 3
    sse = float(resid @ resid)
    var = sse / dof
    cov = var * np.linalg.pinv(design[keep].T @ design[keep])
    return np.asarray(coef, dtype=np.float64), cov, float(np.sqrt(var)), dof, sse


def fit_population(table: DurationTable, base: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The population (the keys of `presets/paper.json`'s `population`) and a report of the fit.

    Args:
        table: the measurements (`dataset.read_csv`).
        base: a population dict supplying the keys in `NOT_ESTIMATED`.

    Raises:
        InputError: fewer than 3 subjects, or a subject with fewer than 8 steps (its line and
            learning effect cannot be told apart).
    """
    from scipy.optimize import minimize_scalar

    seqs = _sequences(table)
    if len(seqs) < 3:
        raise InputError(f"a population needs ≥ 3 subjects (got {len(seqs)})")
    short = [f"{s} ({len(u)})" for s, u, _ in seqs if len(u) < 8]
    if short:
        raise InputError(
            f"every subject needs ≥ 8 steps to separate its line from its learning effect; too few: {', '.join(short)}"
        )

    def total_sse(log_tau: float) -> float:
        return sum(_subject_fit(u, z, float(np.exp(log_tau)))[4] for _, u, z in seqs)

    grid = np.log(np.geomspace(0.5, 30.0, 25))
    best = int(np.argmin([total_sse(g) for g in grid]))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    tau = float(np.exp(minimize_scalar(total_sse, bounds=(lo, hi), method="bounded").x)) if hi > lo else float(
        np.exp(grid[best]))

    fits = [_subject_fit(u, z, tau) for _, u, z in seqs]
    coef = np.array([f[0] for f in fits])
    covs = np.array([f[1] for f in fits])
    sigma = np.array([f[2] for f in fits])
    dof = np.array([f[3] for f in fits], dtype=np.float64)

    line_cov = np.cov(coef[:, :2].T) - covs[:, :2, :2].mean(axis=0)
    offset_var, slope_var = float(line_cov[0, 0]), float(line_cov[1, 1])
    offset_sd, slope_sd = np.sqrt(max(offset_var, 0.0)), np.sqrt(max(slope_var, 0.0))
    corr = float(line_cov[0, 1] / (offset_sd * slope_sd)) if offset_sd > 0 and slope_sd > 0 else 0.0
    corr = float(np.clip(corr, -0.99, 0.99))

    l_mean = float(np.mean(coef[:, 2]))
    l_var = float(np.var(coef[:, 2], ddof=1) - covs[:, 2, 2].mean())
    l_spread = float(np.sqrt(np.log1p(l_var / l_mean**2))) if l_mean > 0 and l_var > 0 else 0.0
    log_var = float(np.var(np.log(sigma), ddof=1) - np.mean(1.0 / (2.0 * dof)))
    noise_spread = float(np.sqrt(log_var)) if log_var > 0 else 0.0

    bolts = table.bolts
    population = {
        "offset_mean": float(np.mean(coef[:, 0])),
        "slope_mean": float(np.mean(coef[:, 1])),
        "offset_sd": float(offset_sd),
        "slope_sd": float(slope_sd),
        "correlation": corr,
        "noise_sd": float(np.mean(sigma)),
        "noise_sd_spread": noise_spread,
        "learning_amplitude": max(l_mean, 0.0),
        "learning_spread": l_spread,
        "learning_decay": tau,
        **{k: base[k] for k in NOT_ESTIMATED},
        "bolt_min": int(np.min(bolts)),
        "bolt_max": int(np.max(bolts)),
    }
    report = {
        "method": "jahir-sim fit-population (per-subject least squares, method-of-moments spreads)",
        "n_subjects": len(seqs),
        "not_estimated": list(NOT_ESTIMATED),
        "clipped_to_zero": [k for k, v in (("offset_sd", offset_var), ("slope_sd", slope_var),
                                           ("learning_spread", l_var), ("noise_sd_spread", log_var)) if v <= 0],
    }
    return population, report
