"""When to deliver: the paper's Kalman timer and the obvious alternatives, batched over episodes.

A policy answers, at the moment the human takes cube k from the gripper (t_pick), "how long will
this step take?" — the robot then plans to arrive at the hand-over position at t_pick + planned.
All policies share the light-barrier override (the runner starts the delivery at once when the
barrier fires first); `reactive` relies on it alone (its planned duration is +inf).

The contract (`Policy`; what a policy of your own implements, see docs/python-api.md):
- One policy object drives B episodes at once: every array it is given or returns has shape (B,),
  one entry per episode (B = the number of seeds in the timing-only mode, B = 1 in physics).
- Per step k = 0, 1, …, K − 1 the runner calls `forecast(bolts)` once, at the pick (bolts: the
  step's bolt counts), then `observe(bolts, measured)` once, when the light barrier fires
  (measured: the step's duration from the pick to the barrier, s); always in that order.
- `forecast` returns a `Forecast`: `planned` (when to arrive, s after the pick; +inf = wait for
  the barrier), `predicted` (the duration it reports, NaN where it makes none), `sigma` (the σ of
  that prediction), `sigma_total` (σ including the measurement noise r), and optionally its own
  predictive 5 % / 95 % quantiles `q05`, `q95` (None: Gaussian, ẑ ∓ 1.645 σ_total).
- No policy is told the durations to come, except the oracle, which is given them when it is built
  (`OraclePolicy(durations)`): it is the lower bound on wait and hold.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jahir_sim.timing.kalman import KalmanParams, KalmanTimer
from jahir_sim.timing.robust import RobustParams, RobustTimer
from jahir_sim.timing.special import ndtr

__all__ = [
    "POLICY_NAMES",
    "FixedPolicy",
    "Forecast",
    "KalmanPolicy",
    "OraclePolicy",
    "Policy",
    "PooledPolicy",
    "QuantilePolicy",
    "ReactivePolicy",
    "RobustPolicy",
    "cost_optimal_arrival",
    "forecast_quantiles",
    "make_policy",
]

FloatArray = NDArray[np.float64]
PolicyName = Literal["kalman", "pooled", "fixed", "reactive", "oracle", "robust", "quantile", "online"]
#: The policies `make_policy` builds (`online` needs the tracker and the hand: `timing.online.OnlinePolicy`).
POLICY_NAMES: tuple[str, ...] = ("kalman", "pooled", "fixed", "reactive", "oracle", "robust", "quantile")
#: z of the 95 % quantile of a normal: a Gaussian predictive's 90 % interval is ẑ ± 1.645 σ_total.
Z95 = 1.6448536269514722


@dataclass(frozen=True)
class Forecast:
    """A policy's answer for one step of B episodes (all arrays of shape (B,))."""

    planned: FloatArray  # planned step duration, s; +inf = wait for the light barrier
    predicted: FloatArray  # reported prediction, s; NaN where the policy makes none
    sigma: FloatArray
    sigma_total: FloatArray
    q05: FloatArray | None = None  # predictive 5 % / 95 % quantiles; None = Gaussian, ẑ ∓ 1.645 σ_total
    q95: FloatArray | None = None


def forecast_quantiles(fc: Forecast) -> tuple[FloatArray, FloatArray]:
    """The forecast's predictive 5 % and 95 % quantiles: its own, or ẑ ∓ 1.645 σ_total (Gaussian)."""
    if fc.q05 is not None and fc.q95 is not None:
        return fc.q05, fc.q95
    return fc.predicted - Z95 * fc.sigma_total, fc.predicted + Z95 * fc.sigma_total


class Policy(Protocol):
    """When to deliver, for B episodes at once (the module docstring has the whole contract)."""

    name: str  # shown in progress lines; the shipped ones use their scenario name

    def forecast(self, bolts: FloatArray) -> Forecast:
        """Plan the coming step at its pick: `bolts` (B,) its bolt counts; arrays of the Forecast (B,)."""
        ...

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        """Learn from the step just measured: `measured` (B,) from the pick to the light barrier, s."""
        ...


class KalmanPolicy:
    """The paper: arrive after the Kalman prediction ẑ, adapting to the subject every step."""

    name = "kalman"

    def __init__(self, params: KalmanParams, batch: int) -> None:
        self.timer = KalmanTimer(params, batch)

    def forecast(self, bolts: FloatArray) -> Forecast:
        z_hat, sigma, sigma_total = self.timer.forecast(bolts)
        return Forecast(z_hat, z_hat, sigma, sigma_total)

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        self.timer.update(bolts, measured)


class RobustPolicy:
    """The switching-regime timer (`timing.robust`): arrive after its predictive mean, which neither
    follows a single long step nor lags behind a lasting change of the person's line."""

    name = "robust"

    def __init__(self, params: RobustParams, batch: int) -> None:
        self.timer = RobustTimer(params, batch)

    def forecast(self, bolts: FloatArray) -> Forecast:
        f = self.timer.forecast(bolts)
        return Forecast(f["predicted"], f["predicted"], f["sigma"], f["sigma_total"], f["q05"], f["q95"])

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        self.timer.update(bolts, measured)


class PooledPolicy:
    """The pooled linear model x0 of the fit (no adaptation); σ from P0 and r, never updated."""

    name = "pooled"

    def __init__(self, params: KalmanParams, batch: int) -> None:
        self.params = params
        self.batch = batch

    def forecast(self, bolts: FloatArray) -> Forecast:
        u = np.broadcast_to(np.asarray(bolts, dtype=np.float64), (self.batch,))
        x0, p0 = self.params.x0, self.params.p0
        z_hat = x0[0] + x0[1] * u
        hph = p0[0, 0] + 2.0 * u * p0[0, 1] + u * u * p0[1, 1]
        return Forecast(z_hat, z_hat, np.sqrt(hph), np.sqrt(hph + self.params.r))

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        return None


class FixedPolicy:
    """A constant planned duration for every step (what a robot without a human model does)."""

    name = "fixed"

    def __init__(self, duration: float, batch: int) -> None:
        if not np.isfinite(duration) or duration <= 0:
            raise ValueError(f"policy fixed: duration must be a finite number > 0 s (got {duration})")
        self.duration = float(duration)
        self.batch = batch

    def forecast(self, bolts: FloatArray) -> Forecast:
        planned = np.full(self.batch, self.duration)
        zeros = np.zeros(self.batch)
        return Forecast(planned, planned, zeros, zeros)

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        return None


class ReactivePolicy:
    """Deliver only when the light barrier fires: the human always waits one delivery motion."""

    name = "reactive"

    def __init__(self, batch: int) -> None:
        self.batch = batch

    def forecast(self, bolts: FloatArray) -> Forecast:
        nan = np.full(self.batch, np.nan)
        return Forecast(np.full(self.batch, np.inf), nan, nan, nan)

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        return None


class OraclePolicy:
    """Knows every step's duration in advance: the lower bound on wait and hold.

    `durations` (B, K): the steps' durations as the light barrier will measure them (from the pick
    to the barrier: the hand's floor and the debounce delay included), given when it is built; the
    only policy that is. Step k's forecast is column k, k = the number of `observe` calls so far.
    """

    name = "oracle"

    def __init__(self, durations: ArrayLike) -> None:
        d = np.asarray(durations, dtype=np.float64)
        if d.ndim != 2 or d.shape[0] < 1:
            raise ValueError(f"policy oracle: durations must be a (B, K) array, one row per episode "
                             f"(got shape {d.shape})")
        self.durations = d
        self.batch = d.shape[0]
        self.step = 0

    def forecast(self, bolts: FloatArray) -> Forecast:
        if self.step >= self.durations.shape[1]:
            raise ValueError(f"policy oracle: asked for step {self.step + 1} of {self.durations.shape[1]}")
        planned = self.durations[:, self.step].copy()
        zeros = np.zeros(self.batch)
        return Forecast(planned, planned, zeros, zeros)

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        self.step += 1


def cost_optimal_arrival(
    mean: FloatArray, sd: FloatArray, deliver: float, cost_wait: float, cost_hold: float
) -> FloatArray:
    """The arrival time a (s after the pick) minimising the expected cost of a step whose duration is
    D ~ N(mean, sd²), when the light barrier caps the human's wait at one delivery:

        C(a) = cost_wait·E[min(a − D, deliver)⁺] + cost_hold·E[(D − a)⁺]
        C'(a) = cost_wait·(F(a) − F(a − deliver)) − cost_hold·(1 − F(a)) = 0

    (F the normal CDF; C' goes from −cost_hold to > 0 once, the normal's hazard rising). Solved by
    bisection on [mean − 8 sd, mean + 8 sd], batched; +inf where cost_wait = 0 (never come early).
    Without the cap it would be the cost_hold / (cost_wait + cost_hold) quantile of D."""
    m = np.asarray(mean, dtype=np.float64)
    s = np.maximum(np.asarray(sd, dtype=np.float64), 1e-9)
    if cost_wait <= 0:
        return np.full(m.shape, np.inf)
    lo, hi = m - 8.0 * s, m + 8.0 * s

    def slope(a: FloatArray) -> FloatArray:
        f = ndtr((a - m) / s)
        return np.asarray(cost_wait * (f - ndtr((a - deliver - m) / s)) - cost_hold * (1.0 - f), dtype=np.float64)

    for _ in range(60):
        mid = 0.5 * (lo + hi)
        neg = slope(mid) < 0
        lo = np.where(neg, mid, lo)
        hi = np.where(neg, hi, mid)
    return np.asarray(0.5 * (lo + hi), dtype=np.float64)


class QuantilePolicy:
    """Arrive at the cost-optimal point of the Kalman predictive N(ẑ, σ_total²), the barrier's cap on
    waiting included (`cost_optimal_arrival`); no tracker. `predicted` reports ẑ, as `kalman` does."""

    name = "quantile"

    def __init__(self, params: KalmanParams, batch: int, deliver: float, costs: tuple[float, float]) -> None:
        self.timer = KalmanTimer(params, batch)
        self.deliver = float(deliver)
        self.costs = (float(costs[0]), float(costs[1]))

    def forecast(self, bolts: FloatArray) -> Forecast:
        z_hat, sigma, sigma_total = self.timer.forecast(bolts)
        planned = cost_optimal_arrival(z_hat, sigma_total, self.deliver, *self.costs)
        return Forecast(planned, z_hat, sigma, sigma_total)

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        self.timer.update(bolts, measured)


def make_policy(
    name: str,
    params: KalmanParams,
    batch: int,
    fixed_duration: float = 11.445,
    robust_params: RobustParams | None = None,
    *,
    deliver: float = 1.5,
    costs: tuple[float, float] = (1.0, 0.25),
    durations: ArrayLike | None = None,
) -> Policy:
    """Build a policy by name; `fixed_duration` defaults to the paper's mean step duration; `robust`
    needs `robust_params`; `deliver` (the delivery motion, s) and `costs` (cost.wait, cost.hold) are
    what `quantile` optimises; `oracle` needs `durations` (batch, K), the steps' durations as the
    barrier will measure them (`OraclePolicy`), which no other policy is given. `online` needs the
    tracker and the hand: build it with `timing.online.OnlinePolicy`."""
    if name == "robust":
        if robust_params is None:
            raise ValueError("policy robust needs robust_params (Scenario.robust_params())")
        return RobustPolicy(robust_params, batch)
    if name == "kalman":
        return KalmanPolicy(params, batch)
    if name == "quantile":
        return QuantilePolicy(params, batch, deliver, costs)
    if name == "pooled":
        return PooledPolicy(params, batch)
    if name == "fixed":
        return FixedPolicy(fixed_duration, batch)
    if name == "reactive":
        return ReactivePolicy(batch)
    if name == "oracle":
        if durations is None:
            raise ValueError("policy oracle needs the steps' durations (durations=, shape (batch, K))")
        oracle = OraclePolicy(durations)
        if oracle.batch != batch:
            raise ValueError(f"policy oracle: durations has {oracle.batch} rows for a batch of {batch}")
        return oracle
    raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICY_NAMES)}")
