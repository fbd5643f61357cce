"""How fast the timing-mode learning environment steps (issue 13's target: ≥ 20,000 decision steps/s
on one core), and the physics-mode one against `jahir-sim run` (target ≤ 1.15×).

    PYTHONPATH=$PWD python scripts/bench_env.py [--scenario scenarios/nominal.toml] [--episodes 5]
    PYTHONPATH=$PWD python scripts/bench_env.py --physics [--episodes 5]     # physics mode only

Physics mode (`--physics`): one-tower episodes of `make(scenario, mode="physics")` (reset included: it
builds the episode's cell), a decision every control tick, with the agent that starts when `kalman`
would, against `run_physics_episode` of the same scenario (policy kalman) and seed — the same
episode, event for event (tests/test_env_physics.py) — interleaved seed by seed after a warm-up;
prints each pair's ratio of wall time and of this process's CPU time (the machine may be shared:
CPU time is what the environment costs), their medians and the ratios of the totals.

Runs whole episodes of `jahir_sim.env.make(scenario)` (a decision every control tick) with an agent
that starts when `kalman` would (the cheapest agent that still ends every step by a start), and the
same through the Gymnasium wrapper; prints decision steps per second of wall time and of process
CPU time (best of the episodes after one warm-up), and `jahir-sim run --mode timing`'s own time for
the same episode beside it. Measured figures only: the machine may be shared.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from jahir_sim.env import make, make_gymnasium
from jahir_sim.episode.timing import cell_timing, run_timing_batch, run_timing_events
from jahir_sim.scenario import load_scenario
from jahir_sim.timing.schedule import scheduled_start

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios/nominal.toml"))
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--physics", action="store_true", help="the physics-mode environment against jahir-sim run")
    args = ap.parse_args()
    if args.physics:
        _physics(args.scenario, args.episodes)
        return
    scenario = load_scenario(args.scenario)
    timing = cell_timing(scenario)
    seeds = list(range(scenario.seed, scenario.seed + args.episodes + 1))
    starts = {s: timing.to_tick(scheduled_start(ev.t_pick, ev.predicted, timing.arrival))[0]
              for s in seeds for ev in [run_timing_events(scenario, [s])]}
    env = make(scenario, seed=seeds[0])
    gym = make_gymnasium(scenario, seed=seeds[0])
    best: dict[str, tuple[float, float]] = {}
    for name in ("dm_env", "gymnasium"):
        rates, cpus = [], []
        for seed in seeds:
            at = starts[seed]
            w0, c0 = time.perf_counter(), time.process_time()
            n = 0
            if name == "dm_env":
                ts = env.reset()
                while not ts.last():
                    ts = env.step(int(env.time >= at[env.step_index] - 1e-9))
                    n += 1
            else:
                gym.reset(seed=seed)
                inner, done = gym.env, False
                while not done:
                    done = gym.step(int(inner.time >= at[inner.step_index] - 1e-9))[2]
                    n += 1
            rates.append(n / (time.perf_counter() - w0))
            cpus.append(n / (time.process_time() - c0))
        best[name] = (max(rates[1:]), max(cpus[1:]))  # the first is the warm-up
        print(f"{name:9s}: {best[name][0]:9.0f} decision steps/s (wall), {best[name][1]:9.0f} (CPU); "
              f"{n} steps an episode; target ≥ 20000: ratio {best[name][0] / 20000:.1f}")
    w0 = time.perf_counter()
    for s in seeds[1:]:
        run_timing_batch(scenario, [s])
    print(f"jahir-sim run --mode timing: {(time.perf_counter() - w0) / args.episodes * 1e3:.1f} ms an episode")


def _physics(path: str, episodes: int) -> None:
    import os
    import statistics

    os.environ.setdefault("MUJOCO_GL", "egl")
    from jahir_sim.env import resolve_scenario
    from jahir_sim.episode.physics import run_physics_episode

    scenario = resolve_scenario(path, {"task.towers": 1, "policy": "kalman"})
    timing = cell_timing(scenario)
    arrival, dt = timing.arrival, timing.control_dt
    env = make(scenario, mode="physics", seed=scenario.seed)
    pairs = []
    for i in range(episodes + 1):
        seed = scenario.seed + i
        env.task.random.seed(seed)  # a freshly seeded task.random: this seed's episode (jahir_sim.env.physics)
        w0, c0 = time.perf_counter(), time.process_time()
        ts, n, total = env.reset(), 0, 0.0
        while not ts.last():
            o = ts.observation
            ts = env.step(int(o["elapsed"] + dt >= o["z_hat"] - arrival - 1e-9))
            n, total = n + 1, total + ts.reward
        t_env, c_env = time.perf_counter() - w0, time.process_time() - c0
        w0, c0 = time.perf_counter(), time.process_time()
        result = run_physics_episode(scenario, seed)
        t_run, c_run = time.perf_counter() - w0, time.process_time() - c0
        note = "" if abs(total + result.summary["cost_total"]) <= 1e-9 else "  (rewards differ from cost_total!)"
        print(f"seed {seed}: env {t_env:6.2f} s ({n} decisions), run_physics_episode {t_run:6.2f} s: ratio "
              f"{t_env / t_run:.3f} wall, {c_env / c_run:.3f} CPU{note}{'  (warm-up)' if i == 0 else ''}")
        if i:
            pairs.append((t_env, t_run, c_env, c_run))
    for name, a, b in (("wall", 0, 1), ("CPU", 2, 3)):
        ratios = [p[a] / p[b] for p in pairs]
        print(f"physics env / run_physics_episode, one tower, {name} time: median {statistics.median(ratios):.3f}, "
              f"totals {sum(p[a] for p in pairs) / sum(p[b] for p in pairs):.3f} (target ≤ 1.15)")

if __name__ == "__main__":
    main()
