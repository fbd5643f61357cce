"""Run episodes by scenario, seed and mode: the entry points the CLI and the sweep call.

- `run_episode(scenario, seed, mode, observers=())` → `EpisodeResult` (one episode).
- `run_batch(scenario_data, seeds, mode)` → one summary dict per seed (`result.SUMMARY_FIELDS`);
  the sweep calls it by name, `"jahir_sim.episodes:run_batch"`, with plain data. The timing mode
  runs the whole batch in one array pass; each episode's numbers depend only on (scenario, its
  seed, mode), never on the other seeds of the batch (except `wall_time`, `real_time_factor`).

Physics mode calls `jahir_sim.episode.run_physics_episode(scenario, seed, observers)`, imported
lazily (MuJoCo is loaded only then). It must draw its human with `draw.draw_episode(scenario,
seed)`, so both modes see the same subject, bolts and durations.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Any, Protocol

from jahir_sim.errors import InputError
from jahir_sim.result import EpisodeResult
from jahir_sim.scenario import Scenario, scenario_from_dict

__all__ = ["MODES", "EpisodeObserver", "physics_runner", "run_batch", "run_episode", "run_episodes"]

MODES: tuple[str, ...] = ("physics", "timing")


class EpisodeObserver(Protocol):
    """Told about each finished step (a `result.STEP_FIELDS` dict) and the whole result at the end."""

    def on_step(self, step: dict[str, Any], n_steps: int) -> None: ...

    def on_end(self, result: EpisodeResult) -> None: ...


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise InputError(f"mode: must be one of {', '.join(MODES)} (got {mode!r})")


def physics_runner() -> Any:
    """`jahir_sim.episode.run_physics_episode`, or an InputError (exit 2) while it does not exist."""
    try:
        module = importlib.import_module("jahir_sim.episode")
    except ModuleNotFoundError as err:
        if err.name != "jahir_sim.episode":
            raise
        module = None
    fn = getattr(module, "run_physics_episode", None)
    if fn is None:
        raise InputError("physics mode is not available yet; use --mode timing")
    return fn


def run_episodes(
    scenario: Scenario, seeds: Sequence[int], mode: str, observers: Sequence[EpisodeObserver] = ()
) -> list[EpisodeResult]:
    """Episodes for each seed: batched in the timing mode, one after another in physics."""
    _check_mode(mode)
    if mode == "timing":
        from jahir_sim.timing_mode import run_timing_batch

        results = run_timing_batch(scenario, seeds)
        for result in results:
            for obs in observers:
                for step in result.steps:
                    obs.on_step(step, len(result.steps))
                obs.on_end(result)
        return results
    run = physics_runner()
    return [run(scenario, int(seed), list(observers)) for seed in seeds]


def run_episode(scenario: Scenario, seed: int, mode: str, observers: Sequence[EpisodeObserver] = ()) -> EpisodeResult:
    """One episode of `scenario` with `seed` in `mode` ("physics" or "timing")."""
    return run_episodes(scenario, [seed], mode, observers)[0]


def run_batch(scenario_data: dict[str, Any], seeds: Sequence[int], mode: str) -> list[dict[str, Any]]:
    """The sweep's episode function: validate the data, run every seed, one summary dict per seed."""
    scenario = scenario_from_dict(scenario_data, source="scenario")
    _check_mode(mode)
    if mode == "timing":
        from jahir_sim.timing_mode import timing_summaries

        return timing_summaries(scenario, seeds)
    return [r.summary for r in run_episodes(scenario, seeds, mode)]
