"""The hand-over timeline of one assembly step, as pure arithmetic on event times (batched).

This is the rule both modes share. The physics runner applies `delivery_start` online at every
control tick; the timing-only mode (`simulate_steps`) applies the same rule to whole arrays of
episodes without physics.

One step k of an episode (times in s from the episode start):
    t_pick      the human takes cube k from the gripper at the hand-over position
    t_ready     the robot waits at its ready pose with cube k+1 (t_pick + fetch, or later)
    t_finish    the human's hand breaks the light barrier: step k is done (t_pick + duration)
    planned     the policy's planned step duration (inf = reactive: wait for the barrier)
    t_start     delivery of cube k+1 starts: at t_pick + planned − deliver, or at once when the
                barrier fires first (the override), but never before the robot is ready
    t_arrive    t_start + deliver: cube k+1 is at the hand-over position
    next t_pick max(t_arrive, t_finish + take): the human takes the cube when both are there (`take`:
                the hand's last bit of motion from breaking the beam to the cube, 0 by default)
    human_wait  max(0, t_arrive − t_finish);   robot_hold  max(0, t_finish − t_arrive)
Event times are seen at control ticks (the barrier is read once a tick), so the timing-only
mode rounds them up to the tick grid as the physics loop does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from jahir_sim.timing.policies import Policy, forecast_quantiles

__all__ = ["CellTiming", "StepEvents", "delivery_start", "scheduled_start", "simulate_steps"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CellTiming:
    """Durations of the robot's motions and the control tick, all in seconds.

    Attributes:
        deliver: ready pose → hand-over position with a cube (the paper's ≈ 1.5 s).
        fetch: from the human's pick until the robot waits at its ready pose with the next cube
            (release, hand-over → slide, grasp, slide → ready).
        first_ready: when the robot first waits at its ready pose holding cube 1.
        control_dt: the control tick; events are detected once a tick.
        take: from the light barrier firing until the hand is at the hand-over position, ready to
            take a cube that is there (the rest of its reach after breaking the beam); 0 = at once.
    """

    deliver: float
    fetch: float
    control_dt: float
    first_ready: float = 0.0
    take: float = 0.0

    def __post_init__(self) -> None:
        for name in ("deliver", "fetch", "control_dt"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"CellTiming.{name} must be a finite number > 0 s (got {value})")
        for name in ("first_ready", "take"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"CellTiming.{name} must be ≥ 0 s (got {getattr(self, name)})")

    def to_tick(self, t: ArrayLike) -> FloatArray:
        """Round event times up to the control-tick grid (tolerant of float noise)."""
        ticks = np.ceil(np.asarray(t, dtype=np.float64) / self.control_dt - 1e-9)
        return np.asarray(ticks * self.control_dt, dtype=np.float64)


def scheduled_start(t_pick: ArrayLike, planned: ArrayLike, deliver: float) -> FloatArray:
    """When the policy wants the delivery to start: t_pick + planned − deliver (inf for reactive)."""
    planned = np.asarray(planned, dtype=np.float64)
    start = np.asarray(t_pick, dtype=np.float64) + planned - deliver
    return np.asarray(np.where(np.isfinite(planned), start, np.inf), dtype=np.float64)


def delivery_start(scheduled: ArrayLike, t_barrier: ArrayLike, t_ready: ArrayLike) -> FloatArray:
    """When the delivery of the next cube starts: at the scheduled time or when the light barrier
    fires (`t_barrier`, inf while it has not), whichever is first — but not before the robot is ready.
    """
    start = np.minimum(np.asarray(scheduled, dtype=np.float64), np.asarray(t_barrier, dtype=np.float64))
    return np.asarray(np.maximum(start, np.asarray(t_ready, dtype=np.float64)), dtype=np.float64)


@dataclass(frozen=True)
class StepEvents:
    """Per-step event times and outcomes of B episodes of K steps: every array has shape (B, K)."""

    t_pick: FloatArray
    t_finish: FloatArray
    t_robot_start: FloatArray
    t_robot_arrive: FloatArray
    measured_duration: FloatArray
    predicted: FloatArray
    sigma: FloatArray
    sigma_total: FloatArray
    barrier_triggered: NDArray[np.bool_]
    human_wait: FloatArray
    robot_hold: FloatArray
    late: FloatArray  # how much later than scheduled the delivery started because the robot was not ready
    q05: FloatArray | None = None  # the policy's predictive 5 % / 95 % quantiles (None: not recorded)
    q95: FloatArray | None = None


def simulate_steps(bolts: ArrayLike, durations: ArrayLike, policy: Policy, timing: CellTiming) -> StepEvents:
    """Run B episodes of K steps as discrete events: `bolts`, `durations` of shape (B, K).

    `durations` are the human's sampled step durations (pick → barrier). The first cube is
    delivered at once (the human waits at the hand-over position at t = 0, so the barrier is
    blocked), so step 1 starts at first_ready + deliver. Step k's delivery is that of cube k+1.
    """
    u = np.atleast_2d(np.asarray(bolts, dtype=np.float64))
    d = np.atleast_2d(np.asarray(durations, dtype=np.float64))
    if u.shape != d.shape:
        raise ValueError(f"bolts and durations must have the same shape (got {u.shape} and {d.shape})")
    n_ep, n_steps = u.shape
    # Step-major (K, B) arrays: every step reads and writes contiguous rows (issue 16).
    u_t, d_t = np.ascontiguousarray(u.T), np.ascontiguousarray(d.T)
    out: dict[str, NDArray[Any]] = {name: np.empty((n_steps, n_ep)) for name in StepEvents.__dataclass_fields__}
    out["barrier_triggered"] = np.empty((n_steps, n_ep), dtype=bool)
    dt = timing.control_dt
    t_pick = timing.to_tick(np.full(n_ep, timing.first_ready + timing.deliver))
    for k in range(n_steps):
        u_k, d_k = u_t[k], d_t[k]
        fc = policy.forecast(u_k, d_k)
        t_finish = _tick(t_pick + d_k, dt)
        t_ready = _tick(t_pick + timing.fetch, dt)
        scheduled = _tick(scheduled_start(t_pick, fc.planned, timing.deliver), dt)
        # delivery_start: the barrier's override, but not before the robot is ready
        first = np.minimum(scheduled, t_finish)
        t_start = np.maximum(first, t_ready)
        # on the tick grid like every event (the motion ends at a tick): t_start + deliver as a float
        # sum could land 1 ulp off the grid and leave a 1e-16 s wait or hold where there is none
        t_arrive = _tick(t_start + timing.deliver, dt)
        measured = np.subtract(t_finish, t_pick, out=out["measured_duration"][k])
        policy.observe(u_k, measured)
        out["t_pick"][k] = t_pick
        out["t_finish"][k] = t_finish
        out["t_robot_start"][k] = t_start
        out["t_robot_arrive"][k] = t_arrive
        out["predicted"][k] = fc.predicted
        out["sigma"][k] = fc.sigma
        out["sigma_total"][k] = fc.sigma_total
        out["q05"][k], out["q95"][k] = forecast_quantiles(fc)
        np.less(t_finish, scheduled, out=out["barrier_triggered"][k])
        gap = t_arrive - t_finish
        np.maximum(gap, 0.0, out=out["human_wait"][k])
        np.maximum(-gap, 0.0, out=out["robot_hold"][k])
        np.maximum(t_start - first, 0.0, out=out["late"][k])
        t_pick = np.maximum(t_arrive, t_finish + timing.take)
    # back to (B, K) C order: numpy's sums over a row then run the same way whatever the batch
    # (a strided row would be summed in another order, and an episode's summary would depend on B)
    return StepEvents(**{name: np.ascontiguousarray(a.T) for name, a in out.items()})


def _tick(t: FloatArray, dt: float) -> FloatArray:
    """`CellTiming.to_tick` on an array, in place (it is the scheduler's most frequent operation)."""
    t /= dt
    t -= 1e-9
    np.ceil(t, out=t)
    t *= dt
    return t
