"""How fast the timing-mode learning environment steps (issue 13's target: ≥ 20,000 decision steps/s
on one core), and the physics-mode one against `jahir-sim run` (target ≤ 1.15×).

    PYTHONPATH=$PWD python scripts/bench_env.py [--scenario scenarios/nominal.toml] [--episodes 5]
    PYTHONPATH=$PWD python scripts/bench_env.py --physics [--episodes 5] [--repeat 2]  # physics mode only

Physics mode (`--physics`): one-tower episodes of `make(scenario, mode="physics")` (reset included: it
builds the episode's cell), a decision every control tick, with the agent that starts when `kalman`
would, against `run_physics_episode` of the same scenario (policy kalman: what `jahir-sim run
--policy kalman` runs in physics mode, without its start-up, progress printer and output files) and
seed — the same episode, event for event (tests/test_env_physics.py; each pair's summed reward is
checked against −cost_total here too). After a warm-up of each, `--repeat` pairs per seed, each
pair back to back, the order alternating (env first, then run first); prints each pair's ratio of
wall time and of this process's CPU time (the machine may be shared: CPU time is what the
environment costs), their medians and quartiles, the ratios of the totals, the ratio of each seed's
fastest runs by CPU time, and the load average before and after.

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
    ap.add_argument("--repeat", type=int, default=2, help="--physics: interleaved pairs per seed")
    args = ap.parse_args()
    if args.physics:
        _physics(args.scenario, args.episodes, args.repeat)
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


def _physics(path: str, episodes: int, repeat: int) -> None:
    import os
    import statistics

    os.environ.setdefault("MUJOCO_GL", "egl")
    from jahir_sim.env import resolve_scenario
    from jahir_sim.episode.physics import run_physics_episode

    scenario = resolve_scenario(path, {"task.towers": 1, "policy": "kalman"})
    timing = cell_timing(scenario)
    arrival, dt = timing.arrival, timing.control_dt
    env = make(scenario, mode="physics", seed=scenario.seed)

    def env_episode(seed: int) -> tuple[float, float, float, int]:
        env.task.random.seed(seed)  # a freshly seeded task.random: this seed's episode (jahir_sim.env.physics)
        w0, c0 = time.perf_counter(), time.process_time()
        ts, n, total = env.reset(), 0, 0.0
        while not ts.last():
            o = ts.observation
            ts = env.step(int(o["elapsed"] + dt >= o["z_hat"] - arrival - 1e-9))
            n, total = n + 1, total + ts.reward
        return time.perf_counter() - w0, time.process_time() - c0, total, n

    def run_episode(seed: int) -> tuple[float, float, float]:
        w0, c0 = time.perf_counter(), time.process_time()
        result = run_physics_episode(scenario, seed)
        return time.perf_counter() - w0, time.process_time() - c0, float(result.summary["cost_total"])

    env_episode(scenario.seed), run_episode(scenario.seed)  # warm-up (first imports, scipy.special)
    load0 = os.getloadavg()
    pairs: list[tuple[float, float, float, float]] = []
    best: list[tuple[float, float]] = []
    for seed in range(scenario.seed + 1, scenario.seed + 1 + episodes):
        mine = []
        for r in range(repeat):  # interleaved, the order alternating: env first, then run first
            if r % 2 == 0:
                t_env, c_env, total, n = env_episode(seed)
                t_run, c_run, cost = run_episode(seed)
            else:
                t_run, c_run, cost = run_episode(seed)
                t_env, c_env, total, n = env_episode(seed)
            note = "" if abs(total + cost) <= 1e-9 else "  (rewards differ from cost_total!)"
            print(f"seed {seed}: env {t_env:5.2f} s ({n} decisions), run_physics_episode {t_run:5.2f} s: ratio "
                  f"{t_env / t_run:.3f} wall, {c_env / c_run:.3f} CPU{note}", flush=True)
            pairs.append((t_env, t_run, c_env, c_run))
            mine.append((c_env, c_run))
        best.append((min(c for c, _ in mine), min(c for _, c in mine)))
    load1 = os.getloadavg()
    for name, a, b in (("wall", 0, 1), ("CPU", 2, 3)):
        ratios = [p[a] / p[b] for p in pairs]
        q1, _, q3 = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else (ratios[0],) * 3
        totals = sum(p[a] for p in pairs) / sum(p[b] for p in pairs)
        print(f"physics env / run_physics_episode, one tower, {name} time: median of {len(ratios)} pairs "
              f"{statistics.median(ratios):.3f} (quartiles {q1:.3f}–{q3:.3f}), totals {totals:.3f} (target ≤ 1.15)")
    print(f"each seed's fastest env / fastest run (CPU), summed over the seeds: "
          f"{sum(e for e, _ in best) / sum(r for _, r in best):.3f}")
    print(f"load average (1, 5, 15 min) before {', '.join(f'{x:.2f}' for x in load0)}; "
          f"after {', '.join(f'{x:.2f}' for x in load1)}")


if __name__ == "__main__":
    main()
