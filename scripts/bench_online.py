"""What the `online` policy costs in a physics episode, and how well the two modes agree with it.

    PYTHONPATH=$PWD python scripts/bench_online.py [--scenario scenarios/nominal.toml] [--towers 1] [--repeat 2]

Runs the scenario's physics episode with `policy = kalman` and `policy = online`, interleaved, best
of --repeat wall times (and process CPU times) each after one warm-up (imports, the cached motion
plan), and prints the ratios (issue 12's target: ≤ 1.2). Then, for every shipped scenario with a robot and `online`, one
tower, the largest difference between physics and timing mode of every event time (target: 50 ms).
Measured figures only: the machine may be shared.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from jahir_sim.episode import run_episode
from jahir_sim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EVENTS = ("t_pick", "t_finish", "t_robot_start", "t_robot_arrive", "human_wait", "robot_hold")
MOVED = {"dropped_bolt": ["disturbance.steps=[4]"], "strategy_change": ["strategy.step=3"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios/nominal.toml"))
    ap.add_argument("--towers", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    scen = {p: load_scenario(args.scenario, [f"policy={p}", f"task.towers={args.towers}"])
            for p in ("kalman", "online")}
    for s in scen.values():
        run_episode(s, s.seed, "physics")  # warm-up
    best = {p: float("inf") for p in scen}
    cpu = {p: float("inf") for p in scen}
    for _ in range(args.repeat):
        for p, s in scen.items():
            t, c = time.perf_counter(), time.process_time()
            run_episode(s, s.seed, "physics")
            best[p] = min(best[p], time.perf_counter() - t)
            cpu[p] = min(cpu[p], time.process_time() - c)
    print(f"{Path(args.scenario).stem}, {args.towers} tower(s): kalman {best['kalman']:.2f} s, online "
          f"{best['online']:.2f} s → {best['online'] / best['kalman']:.3f}× wall (target ≤ 1.2); CPU time of "
          f"this process (less sensitive to a shared machine) {cpu['kalman']:.2f} / {cpu['online']:.2f} s → "
          f"{cpu['online'] / cpu['kalman']:.3f}×")
    worst_all = 0.0
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        if path.stem == "experiment":
            continue
        s = load_scenario(path, ["policy=online", "task.towers=1", *MOVED.get(path.stem, [])])
        ph, ti = run_episode(s, s.seed, "physics"), run_episode(s, s.seed, "timing")
        worst = max(abs((a[k] or 0.0) - (b[k] or 0.0)) for a, b in zip(ph.steps, ti.steps, strict=True) for k in EVENTS)
        worst_all = max(worst_all, worst)
        print(f"  {path.stem:16s} largest physics − timing event difference {1000 * worst:5.1f} ms; cost per step "
              f"{ph.summary['cost_mean']:.3f} (physics) {ti.summary['cost_mean']:.3f} (timing)")
    print(f"largest over the shipped scenarios: {1000 * worst_all:.1f} ms (target 50 ms)")
    assert np.isfinite(worst_all)


if __name__ == "__main__":
    main()
