"""The paper's second module: the online probability that the hand reaches the hand-over position
within Δ, from the Kalman prior and the tracked hand; and the `online` policy built on it (numpy).

Per step (times r in s since the pick; D = the step's duration as the light barrier measures it):

1. **Prior** — the Kalman timer's forecast: D ~ N(ẑ, σ_total²) (see "The line timer" below).
2. **Pace** (tray visits) — the hand's visible sub-actions take V = f·N (N their nominal total,
   `human.agent.StepOutline.visible`), and the human spends the share (1 − p) of the step's deviation
   from the line in them: V − N = (1 − p)·δ, with D = ℓ + δ, ℓ the subject's line. With the Kalman
   split (ℓ − ẑ ~ N(0, σ²), δ ~ N(0, r), r = σ_total² − σ²), an observed y = V̂ − N updates the
   prior as a linear-Gaussian measurement:

       K = (1 − p)·r / ((1 − p)²·r + σ_y²),   m = ẑ + K·y,   s² = σ_total² − K·(1 − p)·r

   V̂ comes from the tray visits seen: the hand enters a `TRAY_RADIUS` ball about the tray at
   r_j = pre + f·n_j (n_j its nominal time), so by least squares f̂ = Σ n_j (r_j − pre) / Σ n_j²,
   V̂ = f̂·N, σ_y = σ_t·N / √(Σ n_j²). p is the pause fraction the module assumes
   (`assumed_pause_fraction`; the human's by default); p = 1 makes the pace worthless (K = 0).
3. **Return reach** — after the last tray visit, the hand rises RETURN_A above `up` (the start of
   the return reach, whose first leg is straight up; hover, place and up itself are all lower) for
   SUSTAIN samples from r_a on. Its minimum-jerk profile g(u) (distance from `up` over nominal
   time u, `StepOutline.return_dist`; the pace does not stretch the way back, f = 1) puts the
   reach's start at r_0 = r_a − f·u_a with g(u_a) = RETURN_A, and the beam break at
   r_c = r_0 + f·(return + over, nominal) + final + debounce: D ~ N(r_c, σ_c²). Without a tray visit
   (no bolts, or none detected) f is fitted from a second point, g(u_b) = RETURN_B passed at r_b:
   f = (r_b − r_a) / (u_b − u_a) (a step compressed below its nominal time compresses it too).
4. **Survival** — at r the barrier has not fired, so D > r:

       P(r, Δ) = P(D ≤ r + Δ | D > r) = 1 − S(r + Δ) / S(r),   S(x) = Φ((m − x) / s)

The positions are smoothed by a causal mean over the last w samples (NaN = lost samples skipped; at
least half of the window present), w = ⌈(4·noise / NEAR_RADIUS)²⌉ so the smoothed noise is a quarter
of the smallest radius; each smoothed sample stands for the time (w − 1)/2 samples back; it is seen
`latency` s after it was taken. When w would exceed MAX_WINDOW (noise > 25 mm at the defaults) the
module uses no tracker feature: it is the prior with survival only, i.e. the `quantile` policy.

**Updates.** The module takes in the samples at the absolute control ticks that are multiples of
`update_ticks` (`online.update_hz`, default 10 Hz); a feature counts from the first update after the
robot has seen it (`on_update_grid`), and in between the decision uses what the last update knew.

**Decision** (`online` policy). Starting the delivery at r makes the cube arrive at r + Δ (Δ the
delivery motion). Waiting one more tick dr instead saves cost.hold·dr if the human is not back by
then and costs cost.wait·dr if he is, so start at the first control tick at which the robot is ready
and P(r, Δ) ≥ q* = cost.hold / (cost.wait + cost.hold); the light barrier still starts it at once if
it fires first. With the tracker blind this is exactly `quantile`'s condition (the module docstring
of `policies.cost_optimal_arrival`, with F conditioned on D > r). A chance constraint keeps the robot
from coming absurdly early: it also waits until P(r, Δ + max_hold) ≥ 1 − hold_risk (the module's
probability that the robot holds longer than `online.max_hold`, default 3 s, is at most
`online.hold_risk`, default 1 %) wherever the module can know more than the prior (a usable
tracker and p < 1: the whole step; p = 1: once the return reach is seen). Knowing only the prior (a
blind tracker) the rule is `quantile`'s. The chance constraint is only as good as the posterior: a
confidently wrong one (the line timer's line seconds off) passes it and the robot holds long. No
bound on the hold can hold before the return reach is seen (until then the model's pause and pace
are unbounded); `online.hold_guard = "hard"` therefore also waits for the return reach
(`HOLD_GUARDS`): a guarantee, at the price of a wait in every step.

**Batches** (the timing mode). `batch_features`, `batch_start_ticks` and `OnlinePolicy.batch_prior`
are the same rule over B episodes' steps at once (arrays; tested equal to the per-episode functions,
event for event); `Detector` is `features` kept up to date one sample at a time (the physics runner).

**The line timer.** Across steps the module learns the subject's line from what the pace showed: a
second Kalman filter (the paper's x0 and P0, Q·LINE_Q_SCALE, r = LINE_R) is fed ℓ̂ = D − δ̂ after each
step whose pace was seen (δ̂ = y / (1 − p)); from the first such step on it gives the prior's line
(z_hat, sigma) and the running mean of δ̂ the deviation's mean (`OnlinePolicy.prior`). ẑ, σ and
σ_total reported per step stay the paper's timer's.

Every feature is a first crossing in sample order computed from the samples up to it, so the same
function on a prefix of a step's samples (the physics runner, tick by tick) and on the whole step
(the timing-only mode) gives the same answers.
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from jahir_sim.timing.kalman import KalmanParams, KalmanTimer
from jahir_sim.timing.policies import Forecast
from jahir_sim.timing.special import log_ndtr
from jahir_sim.timing.tracker import CHUNK, TrackerSpec, TrackerStream

__all__ = [
    "MAX_WINDOW",
    "Features",
    "OnlineSettings",
    "StepPrior",
    "decision_threshold",
    "features",
    "probability",
    "smoothing_window",
]

FloatArray = NDArray[np.float64]

TRAY_RADIUS = 0.03  # m: "at the tray"
TRAY_EXIT = 0.06  # m: left the tray again (hysteresis)
NEAR_RADIUS = 0.02  # m: "at the start of the return reach"
RETURN_A = 0.03  # m from `up`: the return reach has begun
RETURN_B = 0.10  # m from `up`: second point of the fit
MAX_WINDOW = 25
#: `StepTracker.flush` makes runs of at least this many samples at once in numpy (shorter: in Python,
#: cheaper below ~100 samples with the caches warm)
BLOCK_MIN = 64
SUSTAIN = 3  # samples the hand must stay RETURN_A above `up` to count as the return reach
SIGMA_T = 0.05  # s: timing error of a detected tray visit
SIGMA_C = 0.06  # s: sd of the beam crossing predicted from the return reach
LINE_R = 0.25  # s²: measurement noise of the line the pace reveals (D − δ̂), for the line timer
#: The line timer's process noise, a share of the paper's Q: the fitted Q is the spread of per-trial
#: lines fitted to noisy durations (mostly that noise); the drift of a line seen directly is far smaller.
#: Chosen on 300 seeds outside the shipped sweep's (50000–50299; online cost per step at the defaults
#: 0.154 with 0.01, 0.132 with 0.003, worse with 0.03 and 0.1).
LINE_Q_SCALE = 0.003


#: How the hold cap is kept (`online.hold_guard`): `model` (default), the chance constraint under the
#: module's own posterior — a confidently wrong posterior (e.g. the line timer's line seconds off)
#: passes it; `hard` moreover never starts before the return reach is seen, whatever the tracker and
#: the model: from then on the hand is at most the way back from the beam (unpaced: never slower than
#: nominal), so no hold can exceed max(0, way back − Δ) unless the return was detected falsely. With
#: a tracker too noisy to see the return, `hard` is the barrier's (reactive) timing.
HOLD_GUARDS = ("model", "hard")


def smoothing_window(noise: float) -> int | None:
    """Samples averaged so that the smoothed noise is NEAR_RADIUS / 4; None: too noisy to use."""
    w = max(1, math.ceil((4.0 * noise / NEAR_RADIUS) ** 2 - 1e-9))
    return None if w > MAX_WINDOW else w


def decision_threshold(cost_wait: float, cost_hold: float) -> float:
    """q* = cost.hold / (cost.wait + cost.hold): start when P(back within Δ) reaches it."""
    return cost_hold / (cost_wait + cost_hold)


@dataclass(frozen=True)
class OnlineSettings:
    """What the module knows besides the step: tracker, delivery, costs, the assumed pause fraction."""

    tracker: TrackerSpec
    deliver: float
    delay: float  # the light barrier's debounce: beam broken → barrier fires (s)
    control_dt: float
    costs: tuple[float, float] = (1.0, 0.25)
    assumed_pause_fraction: float = 0.5
    max_hold: float = 3.0  # s: ... and start only if P(robot holds longer than this) ≤ hold_risk
    hold_risk: float = 0.01
    update_ticks: int = 10  # the module takes in new samples every this many control ticks (absolute)
    hold_guard: str = "model"  # how the hold cap is kept: see HOLD_GUARDS

    @property
    def threshold(self) -> float:
        return decision_threshold(*self.costs)

    @property
    def window(self) -> int | None:
        return smoothing_window(self.tracker.noise)


@dataclass(frozen=True)
class StepPrior:
    """The prior of a step's duration D = ℓ + δ: the line ℓ ~ N(z_hat, sigma²) and the deviation
    δ ~ N(dev_mean, sigma_total² − sigma²); the paper's timer gives z_hat = ẑ, sigma = σ,
    sigma_total = σ_total, dev_mean = 0, i.e. D ~ N(ẑ, σ_total²)."""

    z_hat: float
    sigma: float
    sigma_total: float
    dev_mean: float = 0.0

    @property
    def mean(self) -> float:
        return self.z_hat + self.dev_mean


@dataclass
class Features:
    """What the module has detected in a step's samples (times in s since the pick, lag-corrected),
    with the time each became known to the robot (`*_seen`, s since the pick)."""

    tray: list[float] = field(default_factory=list)
    tray_seen: list[float] = field(default_factory=list)
    return_a: float = math.nan
    return_b: float = math.nan
    return_seen: float = math.inf
    pace_cache: dict[tuple[int, int], tuple[float, float]] = field(default_factory=dict, repr=False, compare=False)


def _smooth(pos: FloatArray, w: int) -> FloatArray:
    ok = np.isfinite(pos[:, 0])
    x = np.where(ok[:, None], pos, 0.0)
    c = np.concatenate([np.zeros((1, 3)), np.cumsum(x, axis=0)])
    n = np.concatenate([[0], np.cumsum(ok)])
    j = np.arange(pos.shape[0])
    lo = np.maximum(j - w + 1, 0)
    count = n[j + 1] - n[lo]
    out = (c[j + 1] - c[lo]) / np.maximum(count, 1)[:, None]
    out[count < max(1, w // 2)] = np.nan
    return np.asarray(out, dtype=np.float64)


def features(t: FloatArray, pos: FloatArray, outline: Any, settings: OnlineSettings, bolts: int,
             smoothed: FloatArray | None = None) -> Features:
    """Detect tray visits and the return reach in a step's samples: `t` (S,) sample times since the
    pick, `pos` (S, 3) samples (NaN rows lost), `outline` the step's `human.agent.StepOutline`;
    `smoothed`: `_smooth(pos, window)` if already at hand (the physics runner keeps it up to date)."""
    feats = Features()
    w = settings.window
    if w is None or t.size == 0:
        return feats
    lag = (w - 1) / (2.0 * settings.tracker.rate_hz)
    seen = t + settings.tracker.latency
    sm = _smooth(pos, w) if smoothed is None else smoothed
    with np.errstate(invalid="ignore"):
        d_tray = np.linalg.norm(sm - outline.tray, axis=1)
        # after the last bolt only the return reach rises above `up` (hover, place and up are below)
        rise = sm[:, 2] - outline.up[2]
        away = np.where(rise >= RETURN_A, np.linalg.norm(sm - outline.up, axis=1), 0.0)
    # tray visits: entering TRAY_RADIUS after having been beyond TRAY_EXIT (hysteresis)
    label = np.where(d_tray < TRAY_RADIUS, 1, np.where(d_tray > TRAY_EXIT, -1, 0))
    idx = np.where(label != 0, np.arange(label.size), -1)
    last = np.maximum.accumulate(idx)
    state = np.where(last >= 0, label[np.maximum(last, 0)], -1)
    prev = np.concatenate([[-1], state[:-1]])
    entries = np.flatnonzero((state == 1) & (prev != 1))[:bolts]
    feats.tray = [float(t[e] - lag) for e in entries]
    feats.tray_seen = [float(seen[e]) for e in entries]
    if bolts > 0 and entries.size < bolts:
        return feats
    j0 = int(entries[-1]) + 1 if bolts > 0 else 0
    with np.errstate(invalid="ignore"):
        up = rise[j0:] >= RETURN_A
    run = up[: max(up.size - SUSTAIN + 1, 0)].copy()
    for i in range(1, SUSTAIN):  # RETURN_A held for SUSTAIN samples: noise alone rarely does that
        run &= up[i : up.size - SUSTAIN + 1 + i]
    a = np.flatnonzero(run)
    if a.size == 0:
        return feats
    ja = j0 + int(a[0])
    feats.return_a = float(t[ja] - lag)
    if feats.tray:  # the pace is known: the reach's start is all that is needed
        feats.return_seen = float(seen[ja + SUSTAIN - 1])
        return feats
    with np.errstate(invalid="ignore"):
        b = np.flatnonzero(away[ja:] >= RETURN_B)
    if b.size == 0:
        return feats
    jb = ja + int(b[0])
    feats.return_b = float(t[jb] - lag)
    feats.return_seen = float(seen[max(jb, ja + SUSTAIN - 1)])
    return feats


@functools.lru_cache(maxsize=256)
def _entry_fraction(distance: float) -> float:
    """Share of a minimum-jerk reach of `distance` m after which it is within TRAY_RADIUS of its end."""
    frac = max(0.0, 1.0 - TRAY_RADIUS / max(distance, 1e-9))
    lo, hi = 0.0, 1.0  # s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ = frac, by bisection
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if 10 * mid**3 - 15 * mid**4 + 6 * mid**5 < frac:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _entry_nominal(outline: Any, i: int) -> float:
    """Nominal time (after `pre`) at which the hand enters TRAY_RADIUS on its reach for bolt i."""
    return float(outline.tray_out_starts[i] + _entry_fraction(float(outline.tray_distance)) * outline.tray_out_time)


def pace(feats: Features, outline: Any, i: int) -> tuple[float, float]:
    """y = V̂ − N from tray visits 0..i (the visible sub-actions' time beyond nominal, s) and its sd
    σ_y: the least-squares stretch f̂ of r_j = pre + f·n_j over the visits, sd σ_t / √(Σ n_j²)."""
    key = (id(outline), i)
    got = feats.pace_cache.get(key)
    if got is None:
        n = np.array([_entry_nominal(outline, j) for j in range(i + 1)])
        r = np.asarray(feats.tray[: i + 1]) - outline.pre
        ss = float(n @ n)
        f_hat = float(n @ r) / ss
        got = ((f_hat - 1.0) * outline.visible, SIGMA_T * outline.visible / math.sqrt(ss))
        feats.pace_cache[key] = got
    return got


_MARKS: dict[int, tuple[Any, float, float]] = {}


def _return_marks(outline: Any) -> tuple[float, float]:
    """Nominal times into the return reach at RETURN_A and RETURN_B from `up` (cached per outline)."""
    got = _MARKS.get(id(outline))
    if got is None or got[0] is not outline:
        got = (outline, float(np.interp(RETURN_A, outline.return_dist, outline.return_t)),
               float(np.interp(RETURN_B, outline.return_dist, outline.return_t)))
        if len(_MARKS) > 1024:
            _MARKS.clear()
        _MARKS[id(outline)] = got
    return got[1], got[2]


def _posterior(prior: StepPrior, feats: Features, outline: Any, settings: OnlineSettings,
               r: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The module's N(m, s²) of D at times r (s since the pick), from the features seen by then."""
    m = np.full(r.shape, prior.mean)
    s = np.full(r.shape, prior.sigma_total)
    c = 1.0 - settings.assumed_pause_fraction
    var_dev = max(prior.sigma_total**2 - prior.sigma**2, 1e-9)
    if c > 0:
        for i, si in enumerate(feats.tray_seen):
            y, sy = pace(feats, outline, i)
            gain = c * var_dev / (c * c * var_dev + sy * sy)
            now = r >= si - 1e-9
            m[now] = prior.mean + gain * (y - c * prior.dev_mean)
            s[now] = math.sqrt(max(prior.sigma_total**2 - gain * c * var_dev, 1e-6))
    if math.isfinite(feats.return_seen):
        ua, ub = _return_marks(outline)
        if feats.tray:  # the pace does not stretch the way back (`human.agent.UNPACED`)
            f_r = 1.0
        else:
            f_r = (feats.return_b - feats.return_a) / (ub - ua)
        if 0.05 < f_r < 20.0:
            r0 = feats.return_a - f_r * ua
            cross = r0 + f_r * outline.return_nominal + outline.final + settings.delay
            now = r >= feats.return_seen - 1e-9
            m[now] = cross
            s[now] = SIGMA_C
    return m, s


def probability(prior: StepPrior, feats: Features, outline: Any, settings: OnlineSettings,
                r: FloatArray, horizon: float) -> FloatArray:
    """P(D ≤ r + horizon | D > r, what was seen by r) at times r (s since the pick)."""
    r = np.asarray(r, dtype=np.float64)
    m, s = _posterior(prior, feats, outline, settings, r)
    return _log_survival_ratio(m, s, r, horizon)


def start_ok(
    prior: StepPrior, feats: Features, outline: Any, settings: OnlineSettings, r: FloatArray
) -> NDArray[np.bool_]:
    """The decision rule at times r since the pick: P(r, Δ) ≥ q*, and the hold cap where it applies."""
    return start_rule(prior, feats, outline, settings, r)[0]


def start_rule(prior: StepPrior, feats: Features, outline: Any, settings: OnlineSettings,
               r: FloatArray) -> tuple[NDArray[np.bool_], FloatArray]:
    """`start_ok` and P(r, Δ) at times r since the pick."""
    r = np.asarray(r, dtype=np.float64)
    m, s = _posterior(prior, feats, outline, settings, r)
    return _rule(m, s, feats, settings, r)


def _rule(m: FloatArray | float, s: FloatArray | float, feats: Features, settings: OnlineSettings,
          r: FloatArray) -> tuple[NDArray[np.bool_], FloatArray]:
    """The decision at times r from the posterior N(m, s²) there (arrays like r, or one for all)."""
    st = settings
    cap = math.isfinite(st.max_hold)
    # `_log_survival_ratio` for Δ and Δ + max_hold, its log-survivals in one ufunc call (elementwise:
    # the same values)
    x = m - r
    z = np.stack([x / s, (x - st.deliver) / s, (x - (st.deliver + st.max_hold)) / s] if cap
                 else [x / s, (x - st.deliver) / s])
    ls = log_ndtr(z)
    p = np.asarray(-np.expm1(ls[1] - ls[0]), dtype=np.float64)
    ok = p >= st.threshold
    if cap:  # the cap, where the module knows more than the prior
        capped = -np.expm1(ls[2] - ls[0]) >= 1.0 - st.hold_risk
        ok &= capped | ~informed(feats, st, r)
    if st.hold_guard == "hard":  # and never before the return reach is seen
        ok &= r >= feats.return_seen - 1e-9
    return np.asarray(ok, dtype=bool), p


def on_update_grid(feats: Features, t_pick: float, settings: OnlineSettings) -> Features:
    """`feats` with each seen time moved to the module's first update at or after it: updates run at
    the absolute control ticks that are multiples of `update_ticks` (times since the pick t_pick)."""
    dt, m = settings.control_dt, settings.update_ticks

    def grid(seen: float) -> float:
        if not math.isfinite(seen):
            return seen
        tick = math.ceil((t_pick + seen) / dt - 1e-9)
        return (-(-tick // m) * m) * dt - t_pick

    return Features(list(feats.tray), [grid(x) for x in feats.tray_seen], feats.return_a, feats.return_b,
                    grid(feats.return_seen))


def informed(feats: Features, settings: OnlineSettings, r: FloatArray) -> NDArray[np.bool_]:
    """Where (times r since the pick) the module can know more than the prior: throughout the step
    when the tracker is usable and the pace tells (pause fraction < 1); else once the return is seen."""
    if settings.window is not None and settings.assumed_pause_fraction < 1.0:
        return np.ones(r.shape, dtype=bool)
    return np.asarray(r >= feats.return_seen - 1e-9)


class OnlinePolicy:
    """`online`: the Kalman timer gives the prior; the start is decided during the step from the
    tracker (`start_time`, `decide`); `forecast` reports ẑ and plans no start (+inf)."""

    name = "online"

    def __init__(self, params: KalmanParams, batch: int, settings: OnlineSettings) -> None:
        self.timer = KalmanTimer(params, batch)
        self.line_timer = KalmanTimer(KalmanParams(x0=params.x0, Q=params.Q * LINE_Q_SCALE, r=LINE_R, P0=params.p0),
                                      batch)
        self.r = float(params.r)
        self.settings = settings
        self.batch = batch
        nan = np.full(batch, np.nan)
        self.last = Forecast(nan, nan, nan, nan)
        self.line = (nan, nan)
        self.dev_hat = nan.copy()  # this step's deviation seen in the pace (NaN: none)
        self.dev_sum = np.zeros(batch)
        self.dev_n = np.zeros(batch)

    def forecast(self, bolts: FloatArray) -> Forecast:
        z_hat, sigma, sigma_total = self.timer.forecast(bolts)
        line, line_sd, _ = self.line_timer.forecast(bolts)
        self.line = (line, line_sd)
        self.last = Forecast(np.full(self.batch, np.inf), z_hat, sigma, sigma_total)
        self.dev_hat = np.full(self.batch, np.nan)
        return self.last

    def observe(self, bolts: FloatArray, measured: FloatArray) -> None:
        self.timer.update(bolts, measured)
        seen = np.isfinite(self.dev_hat)
        self.line_timer.update(bolts, np.where(seen, measured - self.dev_hat, np.nan))
        self.dev_sum += np.where(seen, self.dev_hat, 0.0)
        self.dev_n += seen

    def prior(self, b: int) -> StepPrior:
        """The prior of episode b's current step (after `forecast`): the paper's timer until the
        tracker has shown a step's deviation, then the line timer (the line the pace revealed)."""
        if self.dev_n[b] == 0:
            return StepPrior(float(self.last.predicted[b]), float(self.last.sigma[b]), float(self.last.sigma_total[b]))
        sd = float(self.line[1][b])
        dev_mean = float(self.dev_sum[b] / self.dev_n[b])
        return StepPrior(float(self.line[0][b]), sd, math.sqrt(sd * sd + self.r), dev_mean)

    def batch_prior(self) -> BatchPrior:
        """`prior(b)` of every episode, as arrays."""
        seen = self.dev_n > 0
        sd = self.line[1]
        with np.errstate(invalid="ignore", divide="ignore"):
            return BatchPrior(np.where(seen, self.line[0], self.last.predicted), np.where(seen, sd, self.last.sigma),
                              np.where(seen, np.sqrt(sd * sd + self.r), self.last.sigma_total),
                              np.where(seen, self.dev_sum / np.where(seen, self.dev_n, 1.0), 0.0))

    def batch_learn_pace(self, feats: BatchFeatures, table: OutlineTable, bolts: NDArray[np.int64]) -> None:
        """`learn_pace` of every episode (its latest tray visit's pace)."""
        c = 1.0 - self.settings.assumed_pause_fraction
        if c <= 0 or feats.tray.shape[1] == 0:
            return
        y, _ = batch_pace(feats, table, bolts)
        got = feats.n_tray > 0
        last = np.take_along_axis(y, np.maximum(feats.n_tray - 1, 0)[:, None], axis=1)[:, 0]
        self.dev_hat = np.where(got, last / c, self.dev_hat)

    def learn_pace(self, b: int, feats: Features, outline: Any) -> None:
        """Remember the deviation δ̂ = y / (1 − p) the pace of this step showed (the latest tray visit)."""
        c = 1.0 - self.settings.assumed_pause_fraction
        if c > 0 and feats.tray:
            self.dev_hat[b] = pace(feats, outline, len(feats.tray) - 1)[0] / c

    def start_time(self, prior: StepPrior, t_s: FloatArray, pos: FloatArray, outline: Any, bolts: int,
                   r_ready: float, r_finish: float, t_pick: float = 0.0) -> tuple[float, Features]:
        """The first control tick r (s since the pick at t_pick) with r_ready ≤ r < r_finish at which
        the robot starts (`start_ok`), from the step's samples (`t_s` since the pick, all taken before
        r_finish), each feature used from the module's first update after it was seen
        (`on_update_grid`); +inf if none (the barrier decides)."""
        st = self.settings
        feats = features(t_s, pos, outline, st, bolts)
        dt = st.control_dt
        n0, n1 = math.ceil(r_ready / dt - 1e-9), math.ceil(r_finish / dt - 1e-9)
        if n1 <= n0:
            return math.inf, feats
        r = np.asarray(np.arange(n0, n1) * dt, dtype=np.float64)
        ok = start_ok(prior, on_update_grid(feats, t_pick, st), outline, st, r)
        hit = np.flatnonzero(ok)
        return (float(r[hit[0]]) if hit.size else math.inf), feats


class Detector:
    """`features` kept up to date one smoothed sample at a time (the physics runner): the same first
    crossings with the same arithmetic, per sample in Python instead of over the step in numpy, so
    each of the module's updates costs the new samples only (tested equal to `features` on every
    prefix)."""

    def __init__(self, outline: Any, settings: OnlineSettings, bolts: int) -> None:
        self.tray_at = tuple(float(v) for v in outline.tray)
        self.up_at = tuple(float(v) for v in outline.up)
        self.bolts = bolts
        w = settings.window
        self.usable = w is not None
        self.lag = ((w or 1) - 1) / (2.0 * settings.tracker.rate_hz)
        self.latency = settings.tracker.latency
        self.n = 0  # samples taken in
        self.inside = False  # the hysteresis state: last decided label was "at the tray"
        self.entries: list[int] = []
        self.j0 = 0 if bolts == 0 else -1  # the first sample the return reach may start at (−1: not yet)
        self.streak = 0  # samples in a row RETURN_A above `up`, from j0 on
        self.ja = -1
        self.jb = -1
        self.away: list[float] = []  # per sample, without a tray visit: for jb's search from ja on

    def take(self, j: int, x: float, y: float, z: float) -> None:
        """Smoothed sample j (NaN: none) — samples come in order."""
        tx, ty, tz = self.tray_at
        dx, dy, dz = x - tx, y - ty, z - tz
        d = math.sqrt(dx * dx + dy * dy + dz * dz)  # NaN for a missing sample: neither label
        if d < TRAY_RADIUS:
            if not self.inside:
                self.entries.append(j)
                if len(self.entries) == self.bolts:
                    self.j0 = j + 1
            self.inside = True
        elif d > TRAY_EXIT:
            self.inside = False
        ux, uy, uz = self.up_at
        rising = z - uz >= RETURN_A
        if self.bolts == 0:
            ex, ey, ez = x - ux, y - uy, z - uz
            self.away.append(math.sqrt(ex * ex + ey * ey + ez * ez) if rising else 0.0)
        if 0 <= self.j0 <= j and self.ja < 0:
            self.streak = self.streak + 1 if rising else 0
            if self.streak == SUSTAIN:
                self.ja = j - SUSTAIN + 1
                if self.bolts == 0:
                    self._find_b(self.ja, j + 1)
        elif self.ja >= 0 and self.bolts == 0 and self.jb < 0:
            self._find_b(j, j + 1)
        self.n = j + 1

    def _find_b(self, lo: int, hi: int) -> None:
        for i in range(lo, hi):
            if self.away[i] >= RETURN_B:
                self.jb = i
                return

    def features(self, t: FloatArray | list[float]) -> Features:
        """`features(t[:n], …)` for the n samples taken in (`t` their times since the pick)."""
        feats = Features()
        if not self.usable or self.n == 0:
            return feats
        found = self.entries[: self.bolts]
        feats.tray = [float(t[e] - self.lag) for e in found]
        feats.tray_seen = [float(t[e] + self.latency) for e in found]
        if self.ja < 0:
            return feats
        feats.return_a = float(t[self.ja] - self.lag)
        if self.bolts > 0:
            feats.return_seen = float(t[self.ja + SUSTAIN - 1] + self.latency)
        elif self.jb >= 0:
            feats.return_b = float(t[self.jb] - self.lag)
            feats.return_seen = float(t[max(self.jb, self.ja + SUSTAIN - 1)] + self.latency)
        return feats


class StepTracker:
    """The `online` policy in a loop that runs tick by tick (the physics runner): collects the tracker
    samples of the current step from the hand body's position at each control tick, and decides at
    a tick whether to start the delivery now — the same functions, on the samples seen so far, as
    `OnlinePolicy.start_time` on a whole step (so both modes decide alike on the same samples)."""

    def __init__(self, policy: OnlinePolicy, stream: Any, outline: Any) -> None:
        self.policy = policy
        self.stream = stream
        self.outline_of = outline  # (bolts, tower_cubes) -> StepOutline
        st = policy.settings
        self.rate, self.dt = st.tracker.rate_hz, st.control_dt
        self.t_pick = math.nan
        self.bolts = 0
        self.outline: Any = None
        self.detector: Detector | None = None
        self.next_i = 0
        self._due = 0
        self._n = 0  # the step's samples processed (`n`: after `flush`)
        self.w = policy.settings.window
        # the step's samples: times since the pick, positions (NaN rows lost), smoothed; Python lists
        # (appending is cheaper than writing numpy rows), as arrays through `t_s`, `pos`, `sm`. The
        # coordinates are flat lists of floats (x0, y0, z0, x1, …), not lists of tuples: floats are
        # not tracked by Python's garbage collector, ~3 tuples a sample kept for a step are (its
        # collections then cost ~2 % of a learning-environment episode)
        self._t: list[float] = []
        self._pos: list[float] = []
        self._sm: list[float] = []
        # the hand positions the samples not yet processed read (flat, as `_pos`): `take` only stores
        # them, `flush` makes the samples (noise, losses, smoothing) when something reads the tracker
        self._raw: list[float] = []
        self.csum: list[float] = [0.0, 0.0, 0.0]  # running sums of the step's samples (flat, as `_pos`)
        self.cnt: list[int] = [0]  # (lost ones as 0) and counts
        self.curve: list[tuple[float, float]] = []  # (t, P(r, Δ)) at the ticks the robot considered
        self._until: int | None = None
        self._from = 0
        # the whole episode, for a recording: samples (t, x, y, z) (`history_samples`, from each
        # finished step's pick time and lists), the probability curve (t, P) and the decisions (t, P)
        self._history: list[tuple[float, list[float], list[float]]] = []
        self.history_curve: list[tuple[float, float]] = []
        self.decisions: list[tuple[float, float]] = []
        self._ok: list[bool] = []
        self._p: list[float] = []
        self._post_key: tuple[Any, ...] | None = None  # the features the cached posterior is of
        self._post = (math.nan, math.nan)

    def begin(self, t_pick: float, bolts: int, tower_cubes: int) -> None:
        """A step starts (the pick at t_pick): its samples are those taken from t_pick on."""
        self.t_pick, self.bolts = t_pick, bolts
        self.outline = self.outline_of(bolts, tower_cubes)
        self.detector = Detector(self.outline, self.policy.settings, bolts)
        self.next_i = math.ceil(t_pick * self.rate - 1e-9)
        self._due = self._due_tick(self.next_i)  # the tick of sample next_i
        self._n = 0
        self._t, self._pos, self._sm, self._raw = [], [], [], []
        self._post_key = None  # a new step, a new prior
        self.csum = [0.0, 0.0, 0.0]
        self.cnt = [0]
        self.curve = []
        self._until = None

    def take(self, tick: int, hand_pos: FloatArray) -> None:
        """After control tick `tick` (the pick tick included): the samples taken at it (`hand_pos`:
        the tracked point of the hand, its grasp site). Only the position is kept here (once per
        sample): the samples are made from it when the tracker is read (`flush`)."""
        if self.outline is None or self._due > tick:
            return
        hand = hand_pos.tolist()
        raw, rate, dt = self._raw, self.rate, self.dt
        i = self.next_i
        while True:
            raw += hand
            i += 1
            due = math.floor(i / rate / dt + 1e-9)  # `_due_tick(i)`, the tick of sample i
            if due > tick:
                break
        self.next_i, self._due = i, due

    def flush(self) -> int:
        """Make the samples whose positions `take` kept (in order: the same samples, bit for bit, as
        making each at its tick); the step's sample count. Short runs one sample at a time in Python
        floats (`_make`), longer ones (the ticks no one read, e.g. the delivery's) at once in numpy
        (`_make_block`) when the stream is a `TrackerStream` (its noise by blocks: `noise_rows`)."""
        raw = self._raw
        if raw:
            m = len(raw) // 3
            if m >= BLOCK_MIN and isinstance(self.stream, TrackerStream):
                self._make_block(raw, m)
            else:
                self._make(raw, m)
            raw.clear()
        return self._n

    def flush_until(self, r: float) -> int:
        """`flush` if a sample not yet made was taken at or before r (s since the pick; the times of
        `sample_times`), else nothing; the samples made. A reader that needs the samples up to r only
        (the learning environment: those seen `latency` s late) so makes them a few at a time."""
        m = len(self._raw) // 3
        if m and (self.next_i - m) / self.rate - self.t_pick <= r:
            return self.flush()
        return self._n

    def _make(self, raw: list[float], m: int) -> None:
        """The next m samples from the positions `raw` (flat), one at a time."""
        # the loop's state and lists bound locally
        rate, t_pick, w = self.rate, self.t_pick, self.w
        times, xyz, sm, cs, cnt = self._t, self._pos, self._sm, self.csum, self.cnt
        nan = math.nan
        need = 0 if w is None else max(1, w // 2)
        j = self._n
        i = self.next_i - m
        stream = self.stream
        rows = stream.rows if isinstance(stream, TrackerStream) else None  # its block's noise read here
        c_at, flat, lost, jb = -1, cast(list[float], []), cast(list[bool], []), 0
        for q in range(0, 3 * m, 3):
            times.append(i / rate - t_pick)
            got: tuple[float, float, float] | None
            if rows is None:
                got = stream.sample_one(i, raw[q], raw[q + 1], raw[q + 2])
            else:  # `TrackerStream.sample_one`, its block looked up once
                if i // CHUNK != c_at:
                    c_at = i // CHUNK
                    flat, lost = rows(c_at)
                    jb = i - c_at * CHUNK
                if lost[jb]:
                    got = None
                else:
                    b3 = 3 * jb
                    got = (raw[q] + flat[b3], raw[q + 1] + flat[b3 + 1], raw[q + 2] + flat[b3 + 2])
                jb += 1
            # `_smooth` one row at a time, with the very same arithmetic (running sums, then the window),
            # in Python floats: the same IEEE operations as numpy's, without its per-call cost
            k = 3 * j
            if got is not None:
                xyz += got
                x, y, z = got
                cs += (cs[k] + x, cs[k + 1] + y, cs[k + 2] + z)
                cnt.append(cnt[j] + 1)
            else:
                xyz += (nan, nan, nan)
                cs += (cs[k] + 0.0, cs[k + 1] + 0.0, cs[k + 2] + 0.0)
                cnt.append(cnt[j])
            if w is not None:
                lo = j - w + 1 if j >= w - 1 else 0
                count = cnt[j + 1] - cnt[lo]
                if count < need:
                    sm += (nan, nan, nan)
                else:
                    a, b, d = k + 3, 3 * lo, max(count, 1)
                    sm += ((cs[a] - cs[b]) / d, (cs[a + 1] - cs[b + 1]) / d, (cs[a + 2] - cs[b + 2]) / d)
            else:
                sm += (nan, nan, nan)
            i, j = i + 1, j + 1
        self._n = j

    def _make_block(self, raw: list[float], m: int) -> None:
        """`_make` in numpy: the same IEEE operations element by element (the running sums are
        sequential accumulations, the window a difference of two of them over the count), so the
        same numbers bit for bit (tests/test_online.py)."""
        j0, i0 = self._n, self.next_i - m
        noise, lost = self.stream.noise_rows(i0, i0 + m)
        pos = np.asarray(raw, dtype=np.float64).reshape(m, 3) + noise
        pos[lost] = np.nan
        self._t += (np.arange(i0, i0 + m) / self.rate - self.t_pick).tolist()
        self._pos += pos.ravel().tolist()
        w = self.w
        cs, cnt = self.csum, self.cnt
        # the running sums and counts from the window's first row before the block on
        first = 0 if w is None else max(0, j0 - w + 1)
        vals = np.where(lost[:, None], 0.0, pos)
        sums = np.empty((j0 - first + 1 + m, 3))
        sums[: j0 - first + 1] = np.reshape(cs[3 * first :], (-1, 3))
        np.add.accumulate(np.concatenate((sums[j0 - first : j0 - first + 1], vals)), axis=0,
                          out=sums[j0 - first :])
        counts = np.empty(j0 - first + 1 + m, dtype=np.int64)
        counts[: j0 - first + 1] = cnt[first:]
        np.add.accumulate(np.concatenate((counts[j0 - first : j0 - first + 1], (~lost).astype(np.int64))),
                          out=counts[j0 - first :])
        cs += sums[j0 - first + 1 :].ravel().tolist()
        cnt += counts[j0 - first + 1 :].tolist()
        if w is None:
            self._sm += [math.nan] * (3 * m)
        else:
            j = np.arange(j0, j0 + m)
            lo = np.where(j >= w - 1, j - w + 1, 0) - first  # rows of `sums`, `counts`
            hi = j + 1 - first
            count = counts[hi] - counts[lo]
            sm = (sums[hi] - sums[lo]) / np.maximum(count, 1)[:, None]
            sm[count < max(1, w // 2)] = np.nan
            self._sm += sm.ravel().tolist()
        self._n = j0 + m

    def _due_tick(self, i: int) -> int:
        """The control tick at which sample i is taken."""
        return math.floor(i / self.rate / self.dt + 1e-9)

    @property
    def n(self) -> int:
        """The step's samples so far."""
        return self.flush()

    @property
    def t_s(self) -> FloatArray:
        """The step's sample times since the pick (n,)."""
        self.flush()
        return np.array(self._t, dtype=np.float64)

    @property
    def pos(self) -> FloatArray:
        """The step's samples (n, 3), NaN rows lost."""
        self.flush()
        return np.array(self._pos, dtype=np.float64).reshape(-1, 3)

    @property
    def sm(self) -> FloatArray:
        """The step's smoothed samples (n, 3): `_smooth(pos, window)`, row by row."""
        self.flush()
        return np.array(self._sm, dtype=np.float64).reshape(-1, 3)

    @property
    def sample_times(self) -> list[float]:
        """`t_s` as the tracker's own list (not a copy: read it, don't change it)."""
        self.flush()
        return self._t

    @property
    def samples(self) -> list[float]:
        """`pos` as the tracker's own flat list x0, y0, z0, x1, … (not a copy)."""
        self.flush()
        return self._pos

    @property
    def smoothed(self) -> list[float]:
        """`sm` as the tracker's own flat list (not a copy)."""
        self.flush()
        return self._sm

    def seen_features(self, r: float) -> Features:
        """The features of the step's samples seen by r (s since the pick): `features` on them, kept
        up to date by the step's `Detector` (calls at r only growing within a step cost the new
        samples only)."""
        return self._features(r)

    def _features(self, r: float) -> Features:
        self.flush()
        n = bisect.bisect_right(self._t, r - self.policy.settings.tracker.latency + 1e-9)
        det = self.detector
        if det is None or n < det.n:  # (the module's updates only move forward: not in a run)
            return features(self.t_s[:n], self.pos[:n], self.outline, self.policy.settings, self.bolts, self.sm[:n])
        if det.usable:
            sm = self._sm
            for j in range(det.n, n):
                det.take(j, sm[3 * j], sm[3 * j + 1], sm[3 * j + 2])
        det.n = n
        return det.features(self._t)

    def decide(self, t: float) -> bool:
        """Start the delivery at tick time t? (the robot is ready, the barrier has not fired). The
        module takes in the samples seen by its last update (a multiple of `update_ticks`); from it,
        the answers for the ticks up to the next update are computed at once."""
        st = self.policy.settings
        tick, m = round(t / self.dt), st.update_ticks
        if self._until is None or tick >= self._until or tick < self._from:
            update = (tick // m) * m
            r_update = update * self.dt - self.t_pick
            feats = on_update_grid(self._features(r_update), self.t_pick, st)
            self._from, self._until = tick, update + m
            r = np.asarray((np.arange(tick, update + m) * self.dt) - self.t_pick, dtype=np.float64)
            r = np.round(r / self.dt) * self.dt
            # every feature known by this update was seen by r[0] (`on_update_grid`): the posterior
            # (what `start_rule` would find at each tick) is the same at all of these ticks, and at
            # every update until a new feature is seen
            key = (len(feats.tray), feats.return_seen, feats.return_a, feats.return_b)
            if key != self._post_key:
                mean, sd = _posterior(self.policy.prior(0), feats, self.outline, st, r[:1])
                self._post_key, self._post = key, (float(mean[0]), float(sd[0]))
            ok, p = _rule(*self._post, feats, st, r)
            self._ok, self._p = ok.tolist(), p.tolist()
        i = tick - self._from
        p_i = self._p[i]
        self.curve.append((t, p_i))
        self.history_curve.append((t, p_i))
        if self._ok[i]:
            self.decisions.append((t, p_i))
        return self._ok[i]

    @property
    def history_samples(self) -> list[tuple[float, float, float, float]]:
        """The finished steps' samples (t, x, y, z), t in s from the episode start."""
        out: list[tuple[float, float, float, float]] = []
        for tp, times, xyz in self._history:
            out.extend((t + tp, x, y, z) for t, x, y, z in zip(times, xyz[::3], xyz[1::3], xyz[2::3], strict=True))
        return out

    def record(self) -> dict[str, Any]:
        """The episode's tracker samples, probability curve, threshold and decisions (for Rerun)."""
        return {"samples": self.history_samples, "curve": self.history_curve,
                "threshold": self.policy.settings.threshold, "decisions": self.decisions}

    def finish(self, t: float) -> Features:
        """The barrier fired at t: what the step's samples showed (the pace is remembered)."""
        feats = self._features(t - self.t_pick + 1e9)  # every sample of the step
        self._history.append((self.t_pick, self._t, self._pos))  # (`begin` makes new lists)
        self.policy.learn_pace(0, feats, self.outline)
        self.outline = None
        return feats


# --- the same module over a batch of episodes (the timing mode) ---------------------------------


@dataclass
class BatchFeatures:
    """`Features` of one step of B episodes as arrays (times in s since each episode's pick): the
    first `n_tray[b]` columns of `tray`/`tray_seen` are episode b's tray visits (NaN / inf after)."""

    tray: FloatArray  # (B, M)
    tray_seen: FloatArray  # (B, M)
    n_tray: NDArray[np.int64]  # (B,)
    return_a: FloatArray  # (B,)
    return_b: FloatArray
    return_seen: FloatArray
    pace_cache: dict[int, tuple[FloatArray, FloatArray]] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def concatenate(cls, parts: list[BatchFeatures], m: int) -> BatchFeatures:
        """The rows of `parts` one after the other, with m visit columns."""
        def wide(a: FloatArray, fill: float) -> FloatArray:
            return np.concatenate([a, np.full((a.shape[0], m - a.shape[1]), fill)], axis=1)

        return cls(np.concatenate([wide(p.tray, np.nan) for p in parts]),
                   np.concatenate([wide(p.tray_seen, np.inf) for p in parts]),
                   np.concatenate([p.n_tray for p in parts]), np.concatenate([p.return_a for p in parts]),
                   np.concatenate([p.return_b for p in parts]), np.concatenate([p.return_seen for p in parts]))

    def episode(self, b: int) -> Features:
        """Episode b's `Features` (what `features` gives on its samples)."""
        n = int(self.n_tray[b])
        return Features([float(x) for x in self.tray[b, :n]], [float(x) for x in self.tray_seen[b, :n]],
                        float(self.return_a[b]), float(self.return_b[b]), float(self.return_seen[b]))


def batch_features(t: FloatArray, xyz: FloatArray, count: NDArray[np.int64], tray: FloatArray, up: FloatArray,
                   bolts: NDArray[np.int64], settings: OnlineSettings) -> BatchFeatures:
    """`features` for B episodes at once: `t` (B, S) sample times since each pick, `xyz` (3, B, S)
    the samples coordinate-major (NaN lost; a row's samples after its `count` are padding, NaN),
    `tray`, `up` (3,) the outlines' tray and return start (the same for every bolt count), `bolts`
    (B,). The same arithmetic in the same order as `features` on each row: equal value for value
    (tested against it)."""
    n_ep, n_s = t.shape
    m_max = int(bolts.max(initial=0))
    nan, inf = np.full(n_ep, np.nan), np.full(n_ep, np.inf)
    out = BatchFeatures(np.full((n_ep, m_max), np.nan), np.full((n_ep, m_max), np.inf), np.zeros(n_ep, np.int64),
                        nan, nan.copy(), inf)
    w = settings.window
    if w is None or n_s == 0:
        return out
    col = np.arange(n_s)
    lag = (w - 1) / (2.0 * settings.tracker.rate_hz)
    # `_smooth`, row by row: running sums from the step's first sample, differences over the window
    csum = np.zeros((3, n_ep, n_s + 1))
    if w == 1 and settings.tracker.dropout == 0:  # nothing lost: NaN only in the padding, after a row's own
        np.cumsum(xyz, axis=2, out=csum[:, :, 1:])
        sm = csum[:, :, 1:] - csum[:, :, :-1]  # lo = j, count 1: a division by 1 changes nothing
    elif w == 1:
        ok = ~np.isnan(xyz[0])
        np.cumsum(np.where(ok, xyz, 0.0), axis=2, out=csum[:, :, 1:])
        sm = csum[:, :, 1:] - csum[:, :, :-1]
        sm[:, ~ok] = np.nan
    else:
        ok = ~np.isnan(xyz[0])
        np.cumsum(np.where(ok, xyz, 0.0), axis=2, out=csum[:, :, 1:])
        n = np.zeros((n_ep, n_s + 1), np.int64)
        np.cumsum(ok, axis=1, out=n[:, 1:])
        lo = np.maximum(col - w + 1, 0)
        cnt = n[:, col + 1] - n[:, lo]
        sm = (csum[:, :, col + 1] - csum[:, :, lo]) / np.maximum(cnt, 1)
        sm[:, cnt < max(1, w // 2)] = np.nan
    tray, up = np.asarray(tray, dtype=np.float64), np.asarray(up, dtype=np.float64)

    def dist(p: FloatArray) -> FloatArray:  # np.linalg.norm(sm - p, axis=1), one coordinate at a time
        dx, dy, dz = sm[0] - p[0], sm[1] - p[1], sm[2] - p[2]
        return np.asarray(np.sqrt(dx * dx + dy * dy + dz * dz), dtype=np.float64)

    with np.errstate(invalid="ignore"):
        d_tray = dist(tray)
        rise = sm[2] - up[2]
        rising = rise >= RETURN_A
        # tray visits: entering TRAY_RADIUS after having been beyond TRAY_EXIT (hysteresis)
        inside, beyond = d_tray < TRAY_RADIUS, d_tray > TRAY_EXIT
    last = np.maximum.accumulate(np.where(inside | beyond, col, -1), axis=1)
    rows = np.arange(n_ep)
    state_in = (last >= 0) & inside[rows[:, None], np.maximum(last, 0)]
    entry = state_in.copy()
    entry[:, 1:] &= ~state_in[:, :-1]
    er, ec = np.nonzero(entry)  # row-major: each row's entries in sample order
    start = np.searchsorted(er, rows)
    rank = np.arange(er.size) - start[er]
    n_found = np.minimum(np.bincount(er, minlength=n_ep), bolts)
    out.n_tray = n_found.astype(np.int64)
    keep = rank < bolts[er]
    er, ec, rank = er[keep], ec[keep], rank[keep]
    out.tray[er, rank] = t[er, ec] - lag
    out.tray_seen[er, rank] = t[er, ec] + settings.tracker.latency
    j0 = np.zeros(n_ep, np.int64)
    done = rank == bolts[er] - 1
    j0[er[done]] = ec[done] + 1
    go = (bolts == 0) | (n_found >= bolts)  # every bolt's visit seen (or none to see)
    span = max(n_s - SUSTAIN + 1, 0)
    run = np.zeros((n_ep, n_s), dtype=bool)
    run[:, :span] = rising[:, :span]
    for i in range(1, SUSTAIN):  # RETURN_A held for SUSTAIN samples (the padding never rises)
        run[:, :span] &= rising[:, i : span + i]
    run &= col >= j0[:, None]
    ja = np.argmax(run, axis=1)
    has_a = go & run[rows, ja]
    out.return_a = np.where(has_a, t[rows, ja] - lag, np.nan)
    seen_a = t[rows, np.minimum(ja + SUSTAIN - 1, n_s - 1)] + settings.tracker.latency
    out.return_seen = np.where(has_a & (bolts > 0), seen_a, np.inf)
    blind = np.flatnonzero(has_a & (bolts == 0))  # no pace: a second point of the return reach
    if blind.size:
        with np.errstate(invalid="ignore"):
            sub = sm[:, blind]
            dx, dy, dz = sub[0] - up[0], sub[1] - up[1], sub[2] - up[2]
            away = np.where(rising[blind], np.sqrt(dx * dx + dy * dy + dz * dz), 0.0)
            far = (away >= RETURN_B) & (col >= ja[blind, None])
        jb = np.argmax(far, axis=1)
        has_b = far[np.arange(blind.size), jb]
        rb = blind[has_b]
        out.return_b[rb] = t[rb, jb[has_b]] - lag
        out.return_seen[rb] = t[rb, np.maximum(jb[has_b], ja[rb] + SUSTAIN - 1)] + settings.tracker.latency
    return out


def batch_on_update_grid(feats: BatchFeatures, t_pick: FloatArray, settings: OnlineSettings) -> BatchFeatures:
    """`on_update_grid` of each row (t_pick (B,))."""
    dt, m = settings.control_dt, settings.update_ticks

    def grid(seen: FloatArray, tp: FloatArray) -> FloatArray:
        fin = np.isfinite(seen)
        tick = np.ceil((tp + np.where(fin, seen, 0.0)) / dt - 1e-9).astype(np.int64)
        return np.where(fin, (-(-tick // m) * m) * dt - tp, seen)

    return BatchFeatures(feats.tray, grid(feats.tray_seen, t_pick[:, None]), feats.n_tray, feats.return_a,
                         feats.return_b, grid(feats.return_seen, t_pick), feats.pace_cache)


@dataclass(frozen=True)
class BatchPrior:
    """`StepPrior` of B episodes (arrays (B,))."""

    z_hat: FloatArray
    sigma: FloatArray
    sigma_total: FloatArray
    dev_mean: FloatArray

    @property
    def mean(self) -> FloatArray:
        return np.asarray(self.z_hat + self.dev_mean, dtype=np.float64)


@dataclass(frozen=True)
class OutlineTable:
    """What `_posterior` reads of the step outlines, per bolt count (index) at one tower level."""

    pre: FloatArray  # (bolts,)
    visible: FloatArray
    nominal: FloatArray  # (M,): `_entry_nominal` of visit j (the same for every bolt count)
    ua: FloatArray  # (bolts,) nominal time into the return at RETURN_A, RETURN_B
    ub: FloatArray
    return_nominal: FloatArray
    final: FloatArray

    @classmethod
    def of(cls, outlines: list[Any]) -> OutlineTable:
        """From the outlines for bolts 0, 1, …, len − 1 (one tower level)."""
        m = len(outlines) - 1
        full = outlines[-1]
        nominal = np.array([_entry_nominal(full, j) for j in range(m)])
        for b, o in enumerate(outlines):  # the visits' nominal times do not depend on the bolt count
            assert all(_entry_nominal(o, j) == nominal[j] for j in range(b))

        def col(fn: Any) -> FloatArray:
            return np.array([float(fn(o)) for o in outlines])

        return cls(col(lambda o: o.pre), col(lambda o: o.visible), nominal,
                   col(lambda o: np.interp(RETURN_A, o.return_dist, o.return_t)),
                   col(lambda o: np.interp(RETURN_B, o.return_dist, o.return_t)),
                   col(lambda o: o.return_nominal), col(lambda o: o.final))


def batch_pace(feats: BatchFeatures, table: OutlineTable, bolts: NDArray[np.int64]) -> tuple[FloatArray, FloatArray]:
    """`pace` of every row after each of its visits j (columns): y, σ_y (B, M); NaN where no visit."""
    got = feats.pace_cache.get(id(table))
    if got is not None:
        return got
    n_ep, m = feats.tray.shape
    y, sy = np.full((n_ep, m), np.nan), np.full((n_ep, m), np.nan)
    visible = table.visible[bolts]
    r = feats.tray - table.pre[bolts][:, None]
    for j in range(m):
        n = table.nominal[: j + 1]
        ss = float(n @ n)
        rows = np.flatnonzero(j < feats.n_tray)
        # n @ r over visits 0..j: numpy's dot product, row by row, as `pace` computes it (a sum
        # written out differs in the last bits: the dot product may fuse multiply and add)
        nr = np.array([float(n @ r_b) for r_b in r[rows, : j + 1]])
        y[rows, j] = (nr / ss - 1.0) * visible[rows]
        sy[rows, j] = SIGMA_T * visible[rows] / math.sqrt(ss)
    feats.pace_cache[id(table)] = (y, sy)
    return y, sy


def _log_survival_ratio(m: FloatArray | float, s: FloatArray | float, r: FloatArray, horizon: float) -> FloatArray:
    """P(D ≤ r + horizon | D > r) for D ~ N(m, s²): 1 − S(r + horizon) / S(r), in logs."""
    log_s_now = log_ndtr((m - r) / s)
    log_s_then = log_ndtr((m - r - horizon) / s)
    return np.asarray(-np.expm1(log_s_then - log_s_now), dtype=np.float64)


def batch_start_ticks(prior: BatchPrior, feats: BatchFeatures, table: OutlineTable, bolts: NDArray[np.int64],
                      settings: OnlineSettings, n0: NDArray[np.int64], n1: NDArray[np.int64]) -> NDArray[np.int64]:
    """`OnlinePolicy.start_time`'s decision for B episodes: the first tick index n in [n0, n1) (r =
    n·dt since the pick) at which `start_rule` holds, from `feats` on the update grid; −1 if none.

    m and s of the posterior change only where a feature is seen, and between two such moments
    P(r, Δ) (and the hold cap's P(r, Δ + max_hold)) rise with r (the normal's hazard rate rises), so
    the first tick of each piece is found by bisection: the same formula at the same ticks as the
    reference's scan of every tick, a few dozen evaluations instead of hundreds."""
    st, dt = settings, settings.control_dt
    n_ep, m = feats.tray.shape
    c = 1.0 - st.assumed_pause_fraction
    pace_seen = c > 0 and m > 0
    y, sy = batch_pace(feats, table, bolts) if pace_seen else (None, None)

    def pieces(prior: BatchPrior) -> tuple[FloatArray, FloatArray]:
        """The posterior on each piece: prior, after visit j (columns 1..m), after the return (m + 1)."""
        mean = prior.mean
        st2 = prior.sigma_total**2
        var_dev = np.maximum(st2 - prior.sigma**2, 1e-9)
        pm = np.empty((n_ep, m + 2))
        ps = np.empty((n_ep, m + 2))
        pm[:, 0], ps[:, 0] = mean, prior.sigma_total
        if y is not None and sy is not None:
            with np.errstate(invalid="ignore"):
                gain = c * var_dev[:, None] / (c * c * var_dev[:, None] + sy * sy)
                pm[:, 1 : m + 1] = mean[:, None] + gain * (y - c * prior.dev_mean[:, None])
                ps[:, 1 : m + 1] = np.sqrt(np.maximum(st2[:, None] - gain * c * var_dev[:, None], 1e-6))
        return pm, ps

    pm, ps = pieces(prior)
    # piece boundaries as times since the pick (seen times; inf: never)
    bound = np.full((n_ep, m + 2), np.inf)
    if pace_seen:
        bound[:, 1 : m + 1] = feats.tray_seen
    has_ret = np.isfinite(feats.return_seen)
    paced = feats.n_tray > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        f_r = np.where(paced, 1.0, (feats.return_b - feats.return_a) / (table.ub[bolts] - table.ua[bolts]))
        ret_ok = has_ret & (0.05 < f_r) & (f_r < 20.0)
        r0 = feats.return_a - f_r * table.ua[bolts]
        cross = r0 + f_r * table.return_nominal[bolts] + table.final[bolts] + st.delay
    pm[:, m + 1], ps[:, m + 1] = cross, SIGMA_C
    bound[:, m + 1] = feats.return_seen
    informed_always = st.window is not None and st.assumed_pause_fraction < 1.0
    capped = math.isfinite(st.max_hold)
    hard = st.hold_guard == "hard"

    def first_tick(x: FloatArray) -> FloatArray:
        """The first tick index n with n·dt ≥ x − 1e-9 (the reference's `r >= x - 1e-9`), as float."""
        fin = np.isfinite(x)
        xx = np.where(fin, x, 0.0) - 1e-9
        k = np.ceil(xx / dt)
        k = np.where((k - 1.0) * dt >= xx, k - 1.0, k)
        k = np.where(k * dt < xx, k + 1.0, k)
        return np.where(fin, k, np.inf)

    tick_bound = first_tick(bound)
    tick_bound[:, 0] = -np.inf

    def piece_of(n: FloatArray) -> NDArray[np.int64]:
        """The piece whose posterior holds at tick n: the last tray visit seen, then the return."""
        k_tray = (tick_bound[:, : m + 1] <= n[:, None]).sum(axis=1) - 1  # 0: the prior; j + 1: visit j
        return np.where(ret_ok & (tick_bound[:, m + 1] <= n), m + 1, k_tray)

    rows = np.arange(n_ep)

    def ok(n: FloatArray, piece: NDArray[np.int64]) -> NDArray[np.bool_]:
        r = n * dt
        mm, ss = pm[rows, piece], ps[rows, piece]
        good = _log_survival_ratio(mm, ss, r, st.deliver) >= st.threshold
        if capped:
            hold_ok = _log_survival_ratio(mm, ss, r, st.deliver + st.max_hold) >= 1.0 - st.hold_risk
            good &= hold_ok if informed_always else (hold_ok | (r < feats.return_seen - 1e-9))
        if hard:
            good &= r >= feats.return_seen - 1e-9
        return np.asarray(good, dtype=bool)

    # every tick where the piece (or `informed`) may change, in order, within [n0, n1)
    cuts = np.concatenate([tick_bound[:, 1:], n0[:, None].astype(np.float64), n1[:, None].astype(np.float64)], axis=1)
    cuts = np.sort(np.clip(cuts, n0[:, None], n1[:, None]), axis=1)
    result = np.full(n_ep, -1, dtype=np.int64)
    undecided = n1 > n0
    for p in range(cuts.shape[1] - 1):
        lo, hi = cuts[:, p], cuts[:, p + 1]
        live = undecided & (hi > lo)
        if not live.any():
            continue
        lo_s = np.where(live, lo, 0.0)
        piece = piece_of(lo_s)
        last = np.where(live, hi - 1.0, 0.0)
        hit = live & ok(last, piece)
        if not hit.any():
            continue
        a, b = lo_s.copy(), last.copy()  # first True in [a, b] (b is True)
        while True:
            open_ = hit & (a < b)
            if not open_.any():
                break
            mid = np.floor((a + b) / 2.0)
            good = ok(np.where(open_, mid, b), piece)
            b = np.where(open_ & good, mid, b)
            a = np.where(open_ & ~good, mid + 1.0, a)
        result[hit] = b[hit].astype(np.int64)
        undecided &= ~hit
    return result
