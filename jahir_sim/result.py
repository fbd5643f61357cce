"""The episode result: per-step records and a summary — the JSON contract other tools read.

```
{"scenario", "seed", "mode",
 "steps": [{step, trial, bolts, true_duration, measured_duration, predicted, sigma, sigma_total,
            t_pick, t_finish, t_robot_start, t_robot_arrive, barrier_triggered, human_wait, robot_hold,
            q05, q95}],
 "summary": {human_wait_mean, human_wait_total, robot_hold_mean, robot_hold_total, rms_all,
             rms_after_adaptation, makespan, barrier_deliveries, limit_ratio_velocity,
             limit_ratio_acceleration, limit_ratio_jerk, min_robot_hand_distance, robot_hand_contacts,
             mujoco_warnings, physics_steps, wall_time, real_time_factor}}
```
Times are seconds of simulated time from the episode start, distances metres. Values that do not
exist for a policy or mode (a reactive policy's prediction, the robot–hand distance without
physics) are JSON `null`. Everything but `wall_time` and `real_time_factor` is identical for the
same seed. Extra keys may be added; none of these is renamed or dropped.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from jahir_sim.fileio import atomic_open
from jahir_sim.timing.schedule import StepEvents, StepSums

__all__ = [
    "ADAPTATION_STEPS",
    "STEP_FIELDS",
    "SUMMARY_FIELDS",
    "EpisodeResult",
    "PhysicsStats",
    "episode_summary",
    "summarize",
    "summary_columns",
    "write_json",
]

STEP_FIELDS: tuple[str, ...] = (
    "step", "trial", "bolts", "true_duration", "measured_duration", "predicted", "sigma", "sigma_total",
    "t_pick", "t_finish", "t_robot_start", "t_robot_arrive", "barrier_triggered", "human_wait", "robot_hold",
    "q05", "q95",
)
SUMMARY_FIELDS: tuple[str, ...] = (
    "human_wait_mean", "human_wait_total", "robot_hold_mean", "robot_hold_total", "rms_all",
    "rms_after_adaptation", "makespan", "barrier_deliveries", "limit_ratio_velocity",
    "limit_ratio_acceleration", "limit_ratio_jerk", "min_robot_hand_distance", "robot_hand_contacts",
    "mujoco_warnings", "physics_steps", "wall_time", "real_time_factor",
)
# The paper's adaptation phase: predictions are scored "after adaptation" from step 3 on.
ADAPTATION_STEPS = 2

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PhysicsStats:
    """What only a rollout can tell (per episode). The timing-only mode leaves these unknown."""

    limit_ratio_velocity: float
    limit_ratio_acceleration: float
    limit_ratio_jerk: float
    min_robot_hand_distance: float | None = None
    robot_hand_contacts: int = 0
    mujoco_warnings: int = 0
    physics_steps: int = 0


def summarize(events: StepEvents | StepSums, adaptation_steps: int = ADAPTATION_STEPS) -> dict[str, FloatArray]:
    """The event-derived summary metrics for each of B episodes (arrays of shape (B,)), from the
    events or from their sums (`timing.schedule.StepSums`, what a sweep's batch keeps): the same
    numbers either way (sums are taken step after step, whatever the batch)."""
    sums = events if isinstance(events, StepSums) else StepSums.of_events(events, adaptation_steps)
    if sums.adaptation_steps != adaptation_steps:
        raise ValueError(f"sums were taken with adaptation_steps={sums.adaptation_steps}, not {adaptation_steps}")
    n = sums.steps
    with np.errstate(invalid="ignore", divide="ignore"):  # RMS over no finite error (reactive): NaN
        rms_all = np.sqrt(sums.sq_err / sums.n_err)
        rms_adapted = np.sqrt(sums.sq_err_adapted / sums.n_err_adapted)
    return {
        "human_wait_mean": sums.human_wait / n,
        "human_wait_total": sums.human_wait,
        "robot_hold_mean": sums.robot_hold / n,
        "robot_hold_total": sums.robot_hold,
        "rms_all": rms_all,
        "rms_after_adaptation": rms_adapted,
        "makespan": sums.makespan,
        "barrier_deliveries": sums.barrier,
    }


def episode_summary(
    events: StepEvents,
    index: int,
    physics: PhysicsStats,
    wall_time: float,
    summaries: dict[str, FloatArray] | None = None,
) -> dict[str, Any]:
    """The JSON summary of episode `index` of a batch (`summaries` = `summarize(events)`, if at hand)."""
    i = index
    values = summarize(events) if summaries is None else summaries
    summary = {name: _clean(v[i]) for name, v in values.items()}
    summary["barrier_deliveries"] = int(summary["barrier_deliveries"])
    summary.update({k: _clean(v) for k, v in physics.__dict__.items()})
    makespan = float(events.t_finish[i, -1])
    summary["wall_time"] = wall_time
    summary["real_time_factor"] = makespan / wall_time if wall_time > 0 else None
    return {k: summary[k] for k in SUMMARY_FIELDS}


def summary_columns(
    events: StepEvents | StepSums,
    physics: PhysicsStats,
    wall_time: float,
    summaries: dict[str, FloatArray] | None = None,
) -> dict[str, FloatArray]:
    """The summaries of a whole batch column-wise: each SUMMARY_FIELDS name → a float64 array (B,),
    NaN where `episode_summary` has None; otherwise the same numbers (`wall_time` is per episode)."""
    values = summarize(events) if summaries is None else summaries
    makespan = values["makespan"]
    n = makespan.shape[0]
    columns = {name: np.asarray(v, dtype=np.float64) for name, v in values.items()}
    for name, v in physics.__dict__.items():
        columns[name] = np.full(n, np.nan if v is None else float(v))
    columns["wall_time"] = np.full(n, float(wall_time))
    with np.errstate(divide="ignore", invalid="ignore"):
        columns["real_time_factor"] = makespan / wall_time if wall_time > 0 else np.full(n, np.nan)
    return {k: columns[k] for k in SUMMARY_FIELDS}


def _clean(v: Any) -> Any:
    """numpy scalars → Python; NaN/inf → None (JSON has neither)."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


@dataclass
class EpisodeResult:
    scenario: str
    seed: int
    mode: str
    steps: list[dict[str, Any]]
    summary: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_events(
        cls,
        *,
        scenario: str,
        seed: int,
        mode: str,
        events: StepEvents,
        index: int,
        bolts: FloatArray,
        true_duration: FloatArray,
        steps_per_trial: int,
        physics: PhysicsStats,
        wall_time: float,
        summaries: dict[str, FloatArray] | None = None,
    ) -> EpisodeResult:
        """Episode `index` of a batch of events (timing-only mode), or the single physics episode.

        `summaries` is `summarize(events)`, computed once for a whole batch (else here, per call).
        """
        i = index
        steps = []
        for k in range(events.t_pick.shape[1]):
            steps.append({
                "step": k + 1,
                "trial": k // steps_per_trial + 1,
                "bolts": _clean(bolts[k]),
                "true_duration": _clean(true_duration[k]),
                "measured_duration": _clean(events.measured_duration[i, k]),
                "predicted": _clean(events.predicted[i, k]),
                "sigma": _clean(events.sigma[i, k]),
                "sigma_total": _clean(events.sigma_total[i, k]),
                "t_pick": _clean(events.t_pick[i, k]),
                "t_finish": _clean(events.t_finish[i, k]),
                "t_robot_start": _clean(events.t_robot_start[i, k]),
                "t_robot_arrive": _clean(events.t_robot_arrive[i, k]),
                "barrier_triggered": bool(events.barrier_triggered[i, k]),
                "human_wait": _clean(events.human_wait[i, k]),
                "robot_hold": _clean(events.robot_hold[i, k]),
                "q05": None if events.q05 is None else _clean(events.q05[i, k]),
                "q95": None if events.q95 is None else _clean(events.q95[i, k]),
            })
        summary = episode_summary(events, i, physics, wall_time, summaries)
        return cls(scenario, seed, mode, steps, summary)

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": self.scenario, "seed": self.seed, "mode": self.mode,
                "steps": self.steps, "summary": self.summary, **self.extra}


def write_json(path: str | Path, data: dict[str, Any], flag: str = "--json") -> None:
    """Write JSON atomically (temp file + rename), so a crash never leaves half a file; `flag` is
    named in a write error's message."""
    with atomic_open(path, flag=flag) as fh:
        json.dump(data, fh, indent=1, allow_nan=False)
        fh.write("\n")
