"""The closed loop's cost, in one run: runner overhead over bare MuJoCo, and timing vs physics mode.

    PYTHONPATH=. python scripts/bench.py [--scenario scenarios/nominal.toml] [--towers 6] [--episodes 100000]

1. The physics episode (`episode.run_physics_episode`) against bare `mj_step` on the same model
   for the same number of physics steps (target ≤ 1.10×), measured two ways:
   a. the time spent inside `mj_step` during the episode itself (the runner sums it: the same
      steps on exactly the same states), so wall / that = the runner's overhead;
   b. a bare loop replaying the episode's own commands (arm and gripper ctrl, hand mocap,
      recorded once per control tick in a separate recording run) with only `mj_step(m, d, n_sub)`
      per tick, from the episode's initial state. The replay has no hand welds and no cube
      teleports, so the handed-over cubes fall instead of being built into towers: it does less
      contact work than the episode, and this ratio overstates the overhead.
2. Timing-only episodes per second (`timing_mode.timing_summaries`, batched over `--episodes`
   seeds) against physics episodes per second. Target ≥ 10⁴×.

Prints measured figures only; targets are compared in the README, never asserted in tests.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import mujoco
import numpy as np

import jahir_sim.episode as episode_module
from jahir_sim.episode import run_physics_episode
from jahir_sim.scenario import load_scenario
from jahir_sim.timing_mode import timing_summaries


class _Commands:
    """Records ctrl and mocap at every control tick (the inputs of the bare replay) and the start state."""

    def __init__(self) -> None:
        self.ctrl: list[np.ndarray] = []
        self.mocap: list[np.ndarray] = []
        self.model: Any = None
        self.start: Any = None

    def on_start(self, cell: Any, data: Any) -> None:
        self.model = cell.model
        self.start = mujoco.MjData(cell.model)
        mujoco.mj_copyData(self.start, cell.model, data)

    def on_tick(self, t: float, data: Any, blocked: bool) -> None:
        self.ctrl.append(data.ctrl.copy())
        self.mocap.append(data.mocap_pos.copy())


def _bare(model: Any, start: Any, ctrl: np.ndarray, mocap: np.ndarray, n_sub: int) -> float:
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, start)
    t0 = time.perf_counter()
    for i in range(ctrl.shape[0]):
        data.ctrl[:] = ctrl[i]
        data.mocap_pos[:] = mocap[i]
        mujoco.mj_step(model, data, n_sub)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenarios/nominal.toml")
    parser.add_argument("--towers", type=int, default=6)
    parser.add_argument("--episodes", type=int, default=100_000, help="timing-mode batch size")
    parser.add_argument("--repeats", type=int, default=2, help="physics runs (best is reported)")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario, [f"task.towers={args.towers}"])
    seed = scenario.seed
    n_sub = scenario.physics.substeps

    run_physics_episode(scenario, seed)  # warm up: imports, the motion plan (cached per process)
    profiles: list[tuple[float, float]] = []

    class _Profile:
        def on_profile(self, mj_step_time: float, wall_time: float) -> None:
            profiles.append((wall_time, mj_step_time))

    result = None
    for _ in range(args.repeats):
        result = run_physics_episode(scenario, seed, [_Profile()])
    assert result is not None
    wall, in_loop = min(profiles)
    steps = result.summary["physics_steps"]

    rec = _Commands()
    scenario_rec = scenario.model_copy(deep=True)
    scenario_rec.physics.record_hz = 1.0 / scenario.physics.control_dt
    saved = episode_module.DISTANCE_EVERY
    run_physics_episode(scenario_rec, seed, [rec])
    episode_module.DISTANCE_EVERY = saved
    ctrl, mocap = np.array(rec.ctrl), np.array(rec.mocap)
    bare = min(_bare(rec.model, rec.start, ctrl, mocap, n_sub) for _ in range(args.repeats))
    print(f"physics episode: {len(result.steps)} steps, {result.summary['makespan']:.1f} s simulated, "
          f"{steps} physics steps")
    print(f"  episode wall time      {wall:8.3f} s  ({wall / steps * 1e6:.1f} µs per physics step, "
          f"real-time factor {result.summary['makespan'] / wall:.1f}×)")
    print(f"  bare mj_step replay    {bare:8.3f} s  ({bare / (ctrl.shape[0] * n_sub) * 1e6:.1f} µs per physics step, "
          f"{ctrl.shape[0] * n_sub} steps)")
    print(f"  mj_step inside the run {in_loop:8.3f} s  (the same steps on the same states)")
    print(f"  episode / its mj_step  {wall / in_loop:8.3f}×   (target ≤ 1.10×)")
    print(f"  episode / bare replay  {wall / bare:8.3f}×   (replay without welds, teleports: less contact work)")

    seeds = list(range(args.episodes))
    timing_summaries(scenario, seeds[:10])  # warm up
    t0 = time.perf_counter()
    timing_summaries(scenario, seeds)
    t_wall = time.perf_counter() - t0
    timing_rate = args.episodes / t_wall
    physics_rate = 1.0 / wall
    print(f"timing-only mode: {args.episodes} episodes in {t_wall:.2f} s = {timing_rate:,.0f} episodes/s")
    print(f"  physics mode           {physics_rate:.4f} episodes/s")
    print(f"  timing / physics       {timing_rate / physics_rate:,.0f}×   (target ≥ 10⁴×)")


if __name__ == "__main__":
    main()
