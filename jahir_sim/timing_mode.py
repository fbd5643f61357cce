"""The episode as discrete events, without physics, batched over many seeds (numpy; see cell_timing).

For B seeds: the humans come from `draw.draw_episodes` (the same draw as the physics runner's),
one policy object drives all B episodes at once, and `timing.schedule.simulate_steps` applies the
shared hand-over rule on the control-tick grid. The robot's motion times and the hand's take time
come from `cell_timing`, i.e. `cell_motions.scenario_cell_plan(scenario).timing`: the motions the
physics runner plays back, planned once per cell and motion settings (cached; compiling the cell
once for its site poses is the only MuJoCo use here). The summary's limit ratios are those of the
planned motions (the physics episode's commanded trajectory is the same motions played back).

Light barrier: it fires `barrier.debounce_ticks − 1` ticks after the tick at which the hand
arrives (it must see the hand on `debounce_ticks` consecutive ticks), so the timeline uses the
sampled duration plus that delay; `true_duration` in the result is the sampled one.

Experiment mode (`task.robot = false`, the paper's section 2): no robot; the cube is always there
and the durations between grasps at the slide are the sampled durations. The steps' robot fields,
wait and hold are null; `predicted` is what the scenario's policy would have forecast.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from jahir_sim.dataset import DurationTable
from jahir_sim.draw import EpisodeDraws, draw_episodes
from jahir_sim.result import (
    ADAPTATION_STEPS,
    SUMMARY_FIELDS,
    EpisodeResult,
    PhysicsStats,
    episode_summary,
    summarize,
    summary_columns,
)
from jahir_sim.scenario import Scenario
from jahir_sim.timing.kalman import KalmanParams
from jahir_sim.timing.policies import Policy, forecast_quantiles, make_policy
from jahir_sim.timing.schedule import CellTiming, StepEvents, StepSums, simulate_steps, simulate_sums

__all__ = [
    "TIMING_STATS",
    "cell_timing",
    "experiment_events",
    "experiment_table",
    "hand_durations",
    "make_scenario_policy",
    "run_timing_batch",
    "run_timing_events",
    "timing_summaries",
    "timing_summary_columns",
]

FloatArray = NDArray[np.float64]

#: What the timing-only mode cannot know: no trajectories sampled (yet), no contacts, no MuJoCo.
TIMING_STATS = PhysicsStats(
    limit_ratio_velocity=float("nan"),
    limit_ratio_acceleration=float("nan"),
    limit_ratio_jerk=float("nan"),
    min_robot_hand_distance=None,
    robot_hand_contacts=0,
    mujoco_warnings=0,
    physics_steps=0,
)


def cell_timing(scenario: Scenario) -> CellTiming:
    """Durations of the robot's motions, the hand's take time and the control tick: planned once per
    cell and motion settings by `cell_motions.scenario_cell_plan` (the physics runner's numbers)."""
    from jahir_sim.cell_motions import scenario_cell_plan

    return scenario_cell_plan(scenario).timing


def timing_stats(scenario: Scenario) -> PhysicsStats:
    """What the timing-only mode reports of the physics: the planned trajectories' worst limit ratios
    (`planned_limit_ratio_*`; the simulated arm's `limit_ratio_*` are unknown without a simulation);
    no distance, contacts or MuJoCo."""
    from jahir_sim.cell_motions import scenario_cell_plan

    if scenario.experiment:
        return TIMING_STATS
    v, a, j = scenario_cell_plan(scenario).limit_ratios
    return PhysicsStats(limit_ratio_velocity=math.nan, limit_ratio_acceleration=math.nan, limit_ratio_jerk=math.nan,
                        planned_limit_ratio_velocity=v, planned_limit_ratio_acceleration=a,
                        planned_limit_ratio_jerk=j)


def make_scenario_policy(scenario: Scenario, batch: int) -> Policy:
    """The scenario's policy for `batch` episodes (the timer's parameters only where needed)."""
    needs_params = scenario.policy in ("kalman", "pooled")
    params = scenario.timer_params() if needs_params else _UNUSED_PARAMS
    robust = scenario.robust_params() if scenario.policy == "robust" else None
    return make_policy(scenario.policy, params, batch, fixed_duration=scenario.fixed_duration, robust_params=robust)


_UNUSED_PARAMS = KalmanParams(x0=np.zeros(2), Q=np.eye(2), r=1.0)  # fixed/reactive/oracle ignore the timer


def _batch_events(scenario: Scenario, seeds: list[int]) -> tuple[EpisodeDraws, StepEvents]:
    draws = draw_episodes(scenario, seeds)
    if scenario.experiment:
        return draws, experiment_events(scenario, draws)
    timing = cell_timing(scenario)
    delay = (scenario.barrier.debounce_ticks - 1) * timing.control_dt
    policy = make_scenario_policy(scenario, len(seeds))
    return draws, simulate_steps(draws.bolts, hand_durations(scenario, draws) + delay, policy, timing)


def run_timing_events(scenario: Scenario, seeds: Sequence[int]) -> StepEvents:
    """The per-step events of `run_timing_batch` as (B, K) arrays (no per-episode records)."""
    return _batch_events(scenario, [int(s) for s in seeds])[1]


#: hand_durations' floor tables per (cell plan, most bolts, joins, experiment); the plan is kept to
#: check the id still names it (plans are cached per cell, so this stays small).
_FLOORS: dict[tuple[int, int, int, bool], tuple[Any, FloatArray]] = {}


def hand_durations(scenario: Scenario, draws: EpisodeDraws) -> FloatArray:
    """The sampled durations, but never shorter than the simulated hand can do the step (its
    reaches at their fastest, `human.agent.HumanAgent.minimum_duration`; experiment mode: grasp to
    grasp): what the physics episode measures, and so what both modes use. Arrays (B, K)."""
    from jahir_sim.cell_motions import scenario_cell_plan
    from jahir_sim.human.agent import HumanAgent

    plan = scenario_cell_plan(scenario)
    joins = scenario.task.joins
    bolts = draws.bolts.astype(np.int64)
    key = (id(plan), int(bolts.max(initial=0)), joins, scenario.experiment)
    cached = _FLOORS.get(key)
    if cached is None or cached[0] is not plan:  # 30 geometric floors in Python: ~1.4 ms, once per plan
        table = HumanAgent(plan.hand, plan.timing.control_dt).floor_table(key[1], joins, scenario.experiment)
        _FLOORS[key] = cached = (plan, table)
    table = cached[1]
    level = np.arange(bolts.shape[1]) % joins
    return np.asarray(np.maximum(draws.durations, table[bolts, level[None, :]]), dtype=np.float64)


def run_timing_batch(scenario: Scenario, seeds: Sequence[int]) -> list[EpisodeResult]:
    """B episodes (one per seed) in the timing-only mode; in experiment mode without the robot.

    `wall_time` of each is the batch's wall time divided by B.
    """
    start = time.perf_counter()
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    draws, events = _batch_events(scenario, seeds)
    summaries = summarize(events)
    stats = timing_stats(scenario)
    wall = (time.perf_counter() - start) / len(seeds)
    name = scenario.name or "scenario"
    return [
        EpisodeResult.from_events(
            scenario=name,
            seed=seed,
            mode="timing",
            events=events,
            index=i,
            bolts=draws.bolts[i],
            true_duration=draws.durations[i],
            steps_per_trial=scenario.task.joins,
            physics=stats,
            wall_time=wall,
            summaries=summaries,
        )
        for i, seed in enumerate(seeds)
    ]


def timing_summaries(scenario: Scenario, seeds: Sequence[int]) -> list[dict[str, Any]]:
    """Only the summaries of `run_timing_batch` (no per-step records): what a sweep stores."""
    start = time.perf_counter()
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    _, events = _batch_events(scenario, seeds)
    summaries = summarize(events)
    wall = (time.perf_counter() - start) / len(seeds)
    stats = timing_stats(scenario)
    return [episode_summary(events, i, stats, wall, summaries) for i in range(len(seeds))]


def timing_summary_columns(scenario: Scenario, seeds: Sequence[int]) -> dict[str, FloatArray]:
    """`timing_summaries` column-wise (`result.summary_columns`): what a sweep stores, without a
    Python dict per episode, nor the (B, K) event arrays (only the sums the summaries need)."""
    start = time.perf_counter()
    if len(seeds) == 0:
        return {k: np.zeros(0) for k in SUMMARY_FIELDS}
    draws = draw_episodes(scenario, seeds, details=False)  # the seeds go to numpy as they are: no Python loop
    if scenario.experiment:
        sums: StepEvents | StepSums = experiment_events(scenario, draws)
    else:
        timing = cell_timing(scenario)
        delay = (scenario.barrier.debounce_ticks - 1) * timing.control_dt
        policy = make_scenario_policy(scenario, len(seeds))
        sums = simulate_sums(draws.bolts, hand_durations(scenario, draws) + delay, policy, timing, ADAPTATION_STEPS)
    wall = (time.perf_counter() - start) / len(seeds)
    return summary_columns(sums, timing_stats(scenario), wall)


def experiment_events(scenario: Scenario, draws: EpisodeDraws) -> StepEvents:
    """The section-2 experiment as events: grasps at the slide back to back, no robot."""
    d = hand_durations(scenario, draws)
    n_ep, n_steps = d.shape
    t_finish = np.cumsum(d, axis=1)
    t_pick = t_finish - d
    policy = make_scenario_policy(scenario, n_ep)
    predicted, sigma, sigma_total, q05, q95 = (np.empty_like(d) for _ in range(5))
    for k in range(n_steps):
        fc = policy.forecast(draws.bolts[:, k], d[:, k])
        predicted[:, k], sigma[:, k], sigma_total[:, k] = fc.predicted, fc.sigma, fc.sigma_total
        q05[:, k], q95[:, k] = forecast_quantiles(fc)
        policy.observe(draws.bolts[:, k], d[:, k])
    nan = np.full_like(d, np.nan)
    return StepEvents(
        t_pick=t_pick,
        t_finish=t_finish,
        t_robot_start=nan,
        t_robot_arrive=nan,
        measured_duration=d.copy(),
        predicted=predicted,
        sigma=sigma,
        sigma_total=sigma_total,
        barrier_triggered=np.zeros(d.shape, dtype=bool),
        human_wait=nan,
        robot_hold=nan,
        late=np.zeros_like(d),
        q05=q05,
        q95=q95,
    )


def experiment_table(scenario: Scenario, seeds: Sequence[int]) -> tuple[DurationTable, dict[str, FloatArray]]:
    """The experiment's durations as a `DurationTable` (one subject per seed, `seed<N>`) and the extra
    columns of `jahir-sim cohort` (learning, noise, disturbance; strategy_phase is a table column).

    Write it with `dataset.write_csv(path, table, columns)`.
    """
    seeds = [int(s) for s in seeds]
    draws = draw_episodes(scenario, seeds)
    n_ep, n_steps = draws.durations.shape
    joins = scenario.task.joins
    k = np.arange(n_steps)
    table = DurationTable(
        subject=np.repeat(np.array([f"seed{s}" for s in seeds], dtype=str), n_steps),
        trial=np.tile(k // joins + 1, n_ep).astype(np.int64),
        step=np.tile(k % joins + 1, n_ep).astype(np.int64),
        bolts=draws.bolts.reshape(-1),
        duration=hand_durations(scenario, draws).reshape(-1),
    )
    table.extra["strategy_phase"] = [str(int(v)) for v in draws.components["strategy_phase"].reshape(-1)]
    columns = {name: draws.components[name].reshape(-1) for name in ("learning", "noise", "disturbance")}
    return table, columns
