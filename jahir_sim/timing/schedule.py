"""The hand-over timeline of one assembly step, as pure arithmetic on event times (batched).

This is the rule both modes share. The physics runner applies `delivery_start` online at every
control tick; the timing-only mode (`simulate_steps`) applies the same rule to whole arrays of
episodes without physics.

One step k of an episode (times in s from the episode start):
    t_pick      the human takes cube k from the gripper at the hand-over position
    t_ready     the robot waits at its ready pose with cube k+1 (t_pick + fetch, or later)
    t_finish    the human's hand breaks the light barrier: step k is done (t_pick + duration)
    planned     the policy's planned step duration (inf = reactive: wait for the barrier); a policy
                with `online_starts(k, t_pick, t_ready, t_finish)` (`online`) decides during the step
    t_start     delivery of cube k+1 starts: at t_pick + planned − arrival, or at once when the
                barrier fires first (the override), but never before the robot is ready
    t_arrive    t_start + deliver: cube k+1 is at the hand-over position (reported as seen:
                t_start + arrive_seen, within a tolerance of the site, a little earlier)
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

from jahir_sim.timing.policies import Forecast, Policy, forecast_quantiles

__all__ = [
    "CellTiming", "StepEvents", "StepSimulator", "StepStart", "delivery_start", "scheduled_start", "simulate_steps",
]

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
        start_seen: from the commanded start of a delivery until the gripper is seen to have left
            the ready pose (the reported `t_robot_start`); 0 = at once.
        arrive_seen: from the commanded start until the gripper is seen at the hand-over position
            (the reported `t_robot_arrive`; within a tolerance, so a little before the motion ends
            at `deliver`); None = `deliver`. The human takes the cube when the motion has ended.
    """

    deliver: float
    fetch: float
    control_dt: float
    first_ready: float = 0.0
    take: float = 0.0
    start_seen: float = 0.0
    arrive_seen: float | None = None

    def __post_init__(self) -> None:
        for name in ("deliver", "fetch", "control_dt"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"CellTiming.{name} must be a finite number > 0 s (got {value})")
        for name in ("first_ready", "take", "start_seen"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"CellTiming.{name} must be ≥ 0 s (got {getattr(self, name)})")

    @property
    def arrival(self) -> float:
        """From the commanded start of a delivery until its cube is seen at the hand-over position (s):
        what a policy schedules against its forecast (`arrive_seen`, or `deliver`)."""
        return self.deliver if self.arrive_seen is None else self.arrive_seen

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
    sim = StepSimulator(bolts, durations, policy, timing)
    online = getattr(policy, "online_starts", None)  # a policy that decides during the step (`online`)
    for k in range(sim.n_steps):
        step = sim.begin(k)
        scheduled = step.scheduled
        if online is not None:  # its start: the first tick in [t_ready, t_finish) it decides on, else inf
            scheduled = np.minimum(scheduled, online(k, step.t_pick, step.t_ready, step.t_finish))
        sim.end(step, scheduled)
    return sim.events()


@dataclass(frozen=True)
class StepStart:
    """Step k of B episodes as it begins (`StepSimulator.begin`): arrays of shape (B,)."""

    k: int
    forecast: Forecast
    t_pick: FloatArray
    t_finish: FloatArray  # when the light barrier fires (on the tick grid)
    t_ready: FloatArray  # when the robot waits at its ready pose with the next cube
    scheduled: FloatArray  # the policy's own scheduled start (inf: none)


class StepSimulator:
    """`simulate_steps` one step at a time, for a caller that decides the start itself (the learning
    environment, `jahir_sim.env`): `begin(k)` gives the step's pick, ready and barrier times and the
    policy's forecast; `end(step, scheduled)` applies the hand-over rule to the start wanted
    (`delivery_start`: the barrier override, never before the robot is ready), records the step and
    tells the policy what was measured. `simulate_steps` is this loop with the policy's own starts."""

    def __init__(self, bolts: ArrayLike, durations: ArrayLike, policy: Policy, timing: CellTiming) -> None:
        u = np.atleast_2d(np.asarray(bolts, dtype=np.float64))
        d = np.atleast_2d(np.asarray(durations, dtype=np.float64))
        if u.shape != d.shape:
            raise ValueError(f"bolts and durations must have the same shape (got {u.shape} and {d.shape})")
        self.u, self.d, self.policy, self.timing = u, d, policy, timing
        self.n_episodes, self.n_steps = u.shape
        out: dict[str, NDArray[Any]] = {name: np.empty(u.shape) for name in StepEvents.__dataclass_fields__}
        out["barrier_triggered"] = np.empty(u.shape, dtype=bool)
        self.out = out
        self.t_pick = timing.to_tick(np.full(self.n_episodes, timing.first_ready + timing.deliver))

    def begin(self, k: int) -> StepStart:
        """Step k begins at the current pick: the policy's forecast, the barrier and ready times."""
        timing, t_pick = self.timing, self.t_pick
        fc = self.policy.forecast(self.u[:, k], self.d[:, k])
        t_finish = timing.to_tick(t_pick + self.d[:, k])
        t_ready = timing.to_tick(t_pick + timing.fetch)
        scheduled = timing.to_tick(scheduled_start(t_pick, fc.planned, timing.arrival))
        return StepStart(k, fc, t_pick, t_finish, t_ready, scheduled)

    def end(self, step: StepStart, scheduled: FloatArray) -> FloatArray:
        """Step k with the delivery wanted at `scheduled` (tick times, inf = wait for the barrier):
        record its events; returns the next pick times (B,)."""
        timing, out, k = self.timing, self.out, step.k
        fc, t_pick, t_finish, t_ready = step.forecast, step.t_pick, step.t_finish, step.t_ready
        t_start = delivery_start(scheduled, t_finish, t_ready)
        # on the tick grid like every event (the motion ends at a tick): t_start + deliver as a float
        # sum could land 1 ulp off the grid and leave a 1e-16 s wait or hold where there is none
        t_done = timing.to_tick(t_start + timing.deliver)
        seen = timing.arrival
        t_arrive = timing.to_tick(t_start + seen) if seen != timing.deliver else t_done
        measured = t_finish - t_pick
        self.policy.observe(self.u[:, k], measured)
        out["t_pick"][:, k] = t_pick
        out["t_finish"][:, k] = t_finish
        out["t_robot_start"][:, k] = timing.to_tick(t_start + timing.start_seen) if timing.start_seen else t_start
        out["t_robot_arrive"][:, k] = t_arrive
        out["measured_duration"][:, k] = measured
        out["predicted"][:, k] = fc.predicted
        out["sigma"][:, k] = fc.sigma
        out["sigma_total"][:, k] = fc.sigma_total
        out["q05"][:, k], out["q95"][:, k] = forecast_quantiles(fc)
        out["barrier_triggered"][:, k] = t_finish < scheduled
        out["human_wait"][:, k] = np.maximum(0.0, t_arrive - t_finish)
        out["robot_hold"][:, k] = np.maximum(0.0, t_finish - t_arrive)
        out["late"][:, k] = np.maximum(0.0, t_start - np.minimum(scheduled, t_finish))
        self.t_pick = np.maximum(t_done, t_finish + timing.take)
        return self.t_pick

    def events(self) -> StepEvents:
        """The events of the steps run so far (all K after the last `end`)."""
        return StepEvents(**self.out)
