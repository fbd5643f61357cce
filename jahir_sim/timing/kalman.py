"""The paper's Kalman timer (section 3), batched over many independent sequences.

State x = [offset, slope] (seconds, seconds per bolt), random walk x_k = x_{k-1} + w, cov(w) = Q.
Measurement z_k = H_k x_k + v with H_k = [1, u_k] (u = bolts) and var(v) = r.

Every step, the first included:
    predict   x̂_{k|k-1} = x̂_{k-1|k-1},   P_{k|k-1} = P_{k-1|k-1} + Q
    report    ẑ_k = H_k x̂_{k|k-1},       σ_k = sqrt(H_k P_{k|k-1} H_kᵀ)          (the paper's σ)
              σ_total,k = sqrt(H_k P_{k|k-1} H_kᵀ + r)   (spread of the *measured* duration)
    update    y = z_k − ẑ_k,  s = H P Hᵀ + r,  K = P Hᵀ / s,  x̂ ← x̂ + K y,  P ← (I − K H) P

The filter is written once, for a batch of B sequences (arrays with a leading axis B); a single
sequence is the batch of one. `KalmanTimer` is the step-by-step form the closed loop uses,
`run_filter` the whole-sequence form `predict` and `replicate` use; `run_filter` is a loop of
`KalmanTimer` steps, so both give the same numbers by construction.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jahir_sim.errors import InputError, short_repr
from jahir_sim.fileio import parse_json, read_text

__all__ = ["FilterOutput", "KalmanParams", "KalmanTimer", "run_filter"]

FloatArray = NDArray[np.float64]


#: Largest magnitude of an entry of x0, Q, P0 or r (s, s², ...). Durations are seconds; beyond this
#: the filter's products (P H, H P Hᵀ with bolt counts) would overflow float64 (a Q of 1e308 gave NaN).
MAX_PARAM = 1e100


def _not_number(value: Any) -> Any:
    """The first item of a (nested) list that is not an int or float (bools count as not), else None."""
    if isinstance(value, list):
        for item in value:
            bad = _not_number(item)
            if bad is not None:
                return bad
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        return value
    return None


@dataclass(frozen=True)
class KalmanParams:
    """x0 (2,), Q (2, 2), r (scalar), P0 (2, 2). P0 defaults to Q, as in the paper's recipe."""

    x0: FloatArray
    Q: FloatArray
    r: float
    P0: FloatArray | None = None

    def __post_init__(self) -> None:
        x0 = np.asarray(self.x0, dtype=np.float64).reshape(-1)
        q = np.asarray(self.Q, dtype=np.float64)
        p0 = q if self.P0 is None else np.asarray(self.P0, dtype=np.float64)
        if x0.shape != (2,):
            raise InputError(f"x0: must be 2 numbers [offset, slope] (got shape {x0.shape})")
        if not np.all(np.isfinite(x0)):
            raise InputError(f"x0: must be finite numbers (got {x0.tolist()})")
        if np.max(np.abs(x0)) > MAX_PARAM:
            raise InputError(f"x0: must be ≤ {MAX_PARAM:g} in magnitude (got {x0.tolist()})")
        for name, m in (("Q", q), ("P0", p0)):
            if m.shape != (2, 2):
                raise InputError(f"{name}: must be a 2×2 matrix (got shape {m.shape})")
            if not np.all(np.isfinite(m)) or not np.allclose(m, m.T):
                raise InputError(f"{name}: must be a finite symmetric matrix (got {m.tolist()})")
            if np.max(np.abs(m)) > MAX_PARAM:
                raise InputError(f"{name}: entries must be ≤ {MAX_PARAM:g} in magnitude, larger ones overflow the "
                                 f"filter's arithmetic (got {m.tolist()})")
            if np.min(np.linalg.eigvalsh(m)) < -1e-12:
                raise InputError(f"{name}: must be positive semi-definite (got {m.tolist()})")
        if not np.isfinite(self.r) or self.r <= 0:
            raise InputError(f"r: must be a finite number > 0 (got {self.r})")
        if self.r > MAX_PARAM:
            raise InputError(f"r: must be ≤ {MAX_PARAM:g} (got {self.r})")
        object.__setattr__(self, "x0", x0)
        object.__setattr__(self, "Q", q)
        object.__setattr__(self, "P0", p0)
        object.__setattr__(self, "r", float(self.r))

    @property
    def p0(self) -> FloatArray:
        """P_{0|0} (always set after construction: Q when P0 was not given)."""
        return cast(FloatArray, self.P0)

    def to_dict(self) -> dict[str, Any]:
        return {"x0": self.x0.tolist(), "Q": self.Q.tolist(), "r": self.r, "P0": self.p0.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str = "params") -> KalmanParams:
        missing = [k for k in ("x0", "Q", "r") if k not in d]
        if missing:
            raise InputError(f"{source}: missing key(s) {', '.join(missing)} (need x0, Q, r; P0 optional)")
        for key in ("x0", "Q", "r", "P0"):  # strict: `true` is not 1, "2" is not 2
            if key == "P0" and d.get(key) is None:
                continue
            bad = _not_number(d[key])
            if bad is not None:
                raise InputError(
                    f"{source}: {key}: must be numbers, not {type(bad).__name__} (got {short_repr(d[key])})"
                )
        try:
            return cls(
                x0=np.asarray(d["x0"], dtype=np.float64),
                Q=np.asarray(d["Q"], dtype=np.float64),
                r=float(d["r"]),
                P0=None if d.get("P0") is None else np.asarray(d["P0"], dtype=np.float64),
            )
        except (TypeError, ValueError) as err:
            if isinstance(err, InputError):
                raise InputError(f"{source}: {err}") from None
            raise InputError(f"{source}: x0, Q, r, P0 must be numbers ({err})") from None

    @classmethod
    def load(cls, path: str | Path) -> KalmanParams:
        path = Path(path)
        text = read_text(path, "a params JSON file", f" (write one with `jahir-sim fit DATA.csv --out {path}`)")
        d = parse_json(text, path)
        if not isinstance(d, dict):
            raise InputError(f"{path}: expected a JSON object with x0, Q, r, P0")
        return cls.from_dict(d, source=str(path))


@dataclass(frozen=True)
class FilterOutput:
    """One-step-ahead forecasts for B sequences of K steps, and the posterior after each update."""

    predicted: FloatArray  # (B, K) ẑ_k = H_k x̂_{k|k-1}
    sigma: FloatArray  # (B, K) sqrt(H P_{k|k-1} Hᵀ), the paper's σ
    sigma_total: FloatArray  # (B, K) sqrt(H P_{k|k-1} Hᵀ + r)
    x_post: FloatArray  # (B, K, 2) x̂_{k|k}
    P_post: FloatArray  # (B, K, 2, 2) P_{k|k}


class KalmanTimer:
    """The filter's state for a batch of B subjects; `forecast` then `update`, once per step.

    `forecast(u)` is pure (it does not change the state); `update(u, z)` applies the time update
    P + Q and the measurement update for the step whose duration z was measured.
    Entries of z that are NaN leave that sequence's state as the time update made it
    (no measurement), which is how padded sequences of unequal length are handled.
    """

    def __init__(self, params: KalmanParams, batch: int = 1) -> None:
        self.params = params
        # x as (2, B) rows (x0, x1) and the symmetric P as (3, B) rows (p00, p01, p11): the whole batch's
        # arithmetic runs on contiguous rows (issue 16: 3.4 → ~0.6 µs per episode and 30 steps against
        # (B, 2, 2) slices), and a row-wise formula of two or three rows is one array operation
        self._x = np.repeat(params.x0[:, None], batch, axis=1)
        self._q = np.array(_sym(params.Q))[:, None]
        self._p = np.repeat(np.array(_sym(params.p0))[:, None], batch, axis=1)
        self._prior = self._p + self._q  # P + Q: what the coming step's forecast and update start from
        self._forecast: tuple[Any, ...] | None = None  # (bolts, ẑ, P Hᵀ, H P Hᵀ) of the last forecast

    @property
    def batch(self) -> int:
        return int(self._x.shape[1])

    @property
    def x(self) -> FloatArray:
        """x̂ of each sequence, (B, 2)."""
        return np.ascontiguousarray(self._x.T)

    @property
    def P(self) -> FloatArray:
        """P of each sequence, (B, 2, 2)."""
        p00, p01, p11 = self._p
        return np.stack([p00, p01, p01, p11], axis=1).reshape(-1, 2, 2)

    def forecast(self, bolts: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """ẑ, σ and σ_total of the coming step for each sequence; `bolts` has shape (B,) or ()."""
        z_hat, ph, hph = self._predict(bolts)
        self._forecast = (bolts, z_hat, ph, hph)
        sigmas = np.empty((2, hph.shape[0]))  # (σ, σ_total): one sqrt of both rows
        np.maximum(hph, 0.0, out=sigmas[0])  # ≥ 0 in exact arithmetic; rounding may leave -1e-17
        np.add(sigmas[0], self.params.r, out=sigmas[1])
        np.sqrt(sigmas, out=sigmas)
        return z_hat, sigmas[0], sigmas[1]

    def _bolts(self, bolts: ArrayLike) -> FloatArray:
        if isinstance(bolts, np.ndarray) and bolts.dtype == np.float64 and bolts.shape == (self.batch,):
            return bolts  # the scheduler's rows: no broadcast view to build
        return np.broadcast_to(np.asarray(bolts, dtype=np.float64), (self.batch,))

    def _predict(self, bolts: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """ẑ = H x̂, P Hᵀ = (ph0, ph1) as (2, B) rows and H P Hᵀ of the prior, for H = [1, u]."""
        u = self._bolts(bolts)
        prior, x = self._prior, self._x
        # (p00 + p01·u, p01 + p11·u), x0 + x1·u and ph0 + ph1·u, each product's array reused for its sum
        ph = np.multiply(prior[1:], u)
        ph += prior[:2]
        z_hat = np.multiply(x[1], u)
        z_hat += x[0]
        hph = np.multiply(ph[1], u)
        hph += ph[0]
        return z_hat, ph, hph

    def update(self, bolts: ArrayLike, durations: ArrayLike) -> None:
        """Advance one step: P ← P + Q, then the measurement update with the measured durations."""
        fc = self._forecast
        # the forecast of these bolts (the same array object) has computed the prediction already
        z_hat, ph, hph = self._predict(bolts) if fc is None or fc[0] is not bolts else fc[1:]
        z = self._bolts(durations)
        prior = self._prior
        s = np.add(hph, self.params.r, out=hph)  # H P Hᵀ + r (hph and ph are this step's own arrays)
        gain = np.divide(ph, s)  # (g0, g1) = P Hᵀ / s
        innovation = np.subtract(z, z_hat)  # not in z_hat's array: the forecast reported it
        seen = np.isfinite(z)
        new_p = np.empty_like(prior)  # (I − K H) P, symmetric: p00 − g0·ph0, p01 − g0·ph1, p11 − g1·ph1
        np.multiply(gain[0], ph, out=new_p[:2])
        np.multiply(gain[1], ph[1], out=new_p[2])
        np.subtract(prior, new_p, out=new_p)
        if not seen.all():
            # a step without a measurement keeps the time update exactly, even when its bolts are
            # NaN padding too (0 · NaN would otherwise poison P)
            gain = np.where(seen, gain, 0.0)
            innovation = np.where(seen, innovation, 0.0)
            new_p = np.where(seen, new_p, prior)
        self._x = self._x + np.multiply(gain, innovation, out=gain)  # x̂ + K y
        self._p = new_p
        self._prior = new_p + self._q
        self._forecast = None


def _sym(m: FloatArray) -> list[float]:
    """(m00, m01, m11) of a symmetric 2×2 matrix (validated symmetric to rounding; the mean of the
    off-diagonal pair)."""
    return [float(m[0, 0]), 0.5 * (float(m[0, 1]) + float(m[1, 0])), float(m[1, 1])]


def run_filter(params: KalmanParams, bolts: ArrayLike, durations: ArrayLike) -> FilterOutput:
    """Filter B sequences of K steps at once: `bolts`, `durations` of shape (B, K) (or (K,) for one).

    NaN durations are steps without a measurement (padding): their forecast is still reported.
    """
    u = np.asarray(bolts, dtype=np.float64)
    z = np.asarray(durations, dtype=np.float64)
    single = u.ndim == 1
    u, z = np.atleast_2d(u), np.atleast_2d(z)
    if u.shape != z.shape:
        raise ValueError(f"bolts and durations must have the same shape (got {u.shape} and {z.shape})")
    if np.any(np.isfinite(z) & ~np.isfinite(u)):
        raise ValueError("bolts must be finite wherever a duration is given (NaN bolts only as padding)")
    n_seq, n_steps = u.shape
    timer = KalmanTimer(params, batch=n_seq)
    predicted = np.empty((n_seq, n_steps))
    sigma = np.empty_like(predicted)
    sigma_total = np.empty_like(predicted)
    x_post = np.empty((n_seq, n_steps, 2))
    p_post = np.empty((n_seq, n_steps, 2, 2))
    for k in range(n_steps):
        predicted[:, k], sigma[:, k], sigma_total[:, k] = timer.forecast(u[:, k])
        timer.update(u[:, k], z[:, k])
        x_post[:, k], p_post[:, k] = timer.x, timer.P
    out = FilterOutput(predicted, sigma, sigma_total, x_post, p_post)
    if single:
        return FilterOutput(*(a[0] for a in (predicted, sigma, sigma_total, x_post, p_post)))
    return out
