#!/usr/bin/env python
"""Sweep throughput: 2 process workers against 1, and Dask (LocalCluster) against the process backend.

    PYTHONPATH=. python scripts/bench_sweep.py [--episodes 8000] [--work 20000] [--episode-fn MOD:FN]

Each configuration runs the same sweep (16 cells: 4 policies × 4 noise levels) into a fresh
directory, timed from the call to the last shard written (pool / cluster start-up included, the
report excluded); the configurations are run --repeat times, interleaved, and the fastest run of
each counts, because a shared machine's load changes from second to second; the median of each
repetition's own ratios (its 2-worker runs back to back, in alternating order) is printed too.
Prints episodes per second and the ratios (issue 6 targets: 2 workers ≥ 1.8 × 1 worker on a quiet
2-core machine; Dask within 10 % of process). It also checks that all runs produced the same rows.

The default episode function is the toy (`jahir_sim.testing.sweep_toy:run_batch`), whose cost per
episode is set by --work (numbers drawn per episode): it measures the sweep machinery alone. For the
real thing (the figures in docs/benchmarks.md):
    --episode-fn jahir_sim.episode:run_batch --scenario scenarios/policy_kalman.toml \
    --episodes 1600000 --batch-size 5000 --repeat 5

`--rss-episodes N` instead runs one sweep of N episodes (the same 16 cells of --scenario, default
scenarios/policy_kalman.toml) the way a user does, `python -m jahir_sim sweep SPEC --out DIR
--workers 2` (report included), and prints its wall time, episodes per second and peak memory: the
largest resident set of any one process of the tree (the kernel's, `getrusage(RUSAGE_CHILDREN)`)
and the peak of the whole tree's summed resident sets (sampled from /proc every 0.1 s; Linux).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from jahir_sim.config import load_toml
from jahir_sim.sweep import SweepPlan, plan_from_data, read_results, run_sweep

TOY = "jahir_sim.testing.sweep_toy:run_batch"


def _plan(args: argparse.Namespace) -> SweepPlan:
    base = load_toml(args.scenario) if args.scenario else {"human": {"noise_sd": 1.0}, "toy": {"work": args.work}}
    data = {
        "base": base,
        "seeds_per_cell": max(1, args.episodes // 16),
        "seed": 1,
        "mode": args.mode,
        "batch_size": args.batch_size,
        "axes": {"human.noise_sd": [0.5, 1.0, 2.0, 4.0], "policy": ["kalman", "pooled", "reactive", "oracle"]},
    }
    return plan_from_data(data, "<bench>")


def _run(plan: SweepPlan, out: Path, episode_fn: str, **kw: Any) -> tuple[float, float]:
    """(total seconds, steady-state seconds per episode): the latter from the shards' mtimes, between
    the first and the last shard written, so pool / cluster start-up does not count."""
    t0 = time.perf_counter()
    run_sweep(plan, out, episode_fn=episode_fn, progress=io.StringIO(), report=False, **kw)
    total = time.perf_counter() - t0
    shards = sorted((p.stat().st_mtime, pq.read_metadata(p).num_rows) for p in (out / "shards").glob("*.parquet"))
    span = shards[-1][0] - shards[0][0]
    rows_after_first = sum(n for _, n in shards[1:])
    return total, span / rows_after_first if rows_after_first and span > 0 else float("nan")


def _tree_rss(root: int) -> int:
    """The summed VmRSS (bytes) of `root` and its descendants, from /proc."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    tree, grew = {root}, True
    while grew:
        more = {pid for pid, ppid in parents.items() if ppid in tree} - tree
        tree |= more
        grew = bool(more)
    total = 0
    for pid in tree:
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) * 1024
        except OSError:
            continue
    return total


def _rss_run(args: argparse.Namespace) -> int:
    scenario = Path(args.scenario or Path(__file__).resolve().parents[1] / "scenarios/policy_kalman.toml").resolve()
    axes = '"human.noise_sd" = [0.5, 1.0, 2.0, 4.0]\npolicy = ["kalman", "pooled", "reactive", "oracle"]\n'
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "rss.toml"
        spec.write_text(f'scenario = {json.dumps(str(scenario))}\nseeds_per_cell = {max(1, args.rss_episodes // 16)}\n'
                        f'seed = 1\nmode = "timing"\nbatch_size = {args.batch_size}\n\n[axes]\n{axes}')
        cmd = [sys.executable, "-m", "jahir_sim", "sweep", str(spec), "--out", str(Path(tmp) / "out"),
               "--workers", str(args.workers)]
        peak = [0]
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

        def sample() -> None:
            while proc.poll() is None:
                peak[0] = max(peak[0], _tree_rss(proc.pid))
                time.sleep(0.1)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        code = proc.wait()
        wall = time.perf_counter() - t0
        sampler.join()
        rows = sum(pq.read_metadata(p).num_rows for p in (Path(tmp) / "out" / "shards").glob("*.parquet"))
    largest = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024  # Linux: KiB
    n = 16 * max(1, args.rss_episodes // 16)
    print(f"sweep of {n:,} timing episodes (16 cells, batch {args.batch_size}), {args.workers} workers, report "
          f"included: exit {code}, {rows:,} rows, {wall:.1f} s = {n / wall:,.0f} episodes/s; "
          f"load average {os.getloadavg()[0]:.2f}")
    print(f"  peak resident memory: largest process {largest / 2**30:.2f} GiB, whole tree (sampled) "
          f"{peak[0] / 2**30:.2f} GiB (target < 2 GB)")
    return 0 if code == 0 and rows == n else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8000)
    parser.add_argument("--batch-size", type=int, default=250)
    parser.add_argument("--work", type=int, default=20000, help="toy: numbers drawn per episode (cost)")
    parser.add_argument("--mode", default="timing", choices=("timing", "physics"))
    parser.add_argument("--episode-fn", default=TOY)
    parser.add_argument("--scenario", default=None, help="base scenario TOML (default: the toy's inline base)")
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs per configuration, interleaved; the fastest counts (the machine may be shared)")
    parser.add_argument("--json", default=None, help="also write the figures to this JSON file")
    parser.add_argument("--rss-episodes", type=int, default=0,
                        help="instead: one `jahir-sim sweep` of this many episodes, its time and peak memory")
    parser.add_argument("--workers", type=int, default=2, help="--rss-episodes: worker processes")
    args = parser.parse_args()
    if args.rss_episodes:
        return _rss_run(args)
    plan = _plan(args)
    print(f"sweep: {plan.n_episodes} episodes, {plan.n_cells} cells, batch {plan.batch_size}, "
          f"episode function {args.episode_fn}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        runs: dict[str, tuple[Path, dict[str, Any]]] = {
            "process, 1 worker (in-process)": (root / "p1", {"workers": 1}),
            "process, 2 workers": (root / "p2", {"workers": 2}),
            "dask LocalCluster, 2 workers": (root / "d2", {"workers": 2, "backend": "dask"}),
        }
        names = list(runs)
        totals: dict[str, list[float]] = {name: [] for name in runs}
        steadies: dict[str, list[float]] = {name: [] for name in runs}
        for rep in range(args.repeat):
            # the two 2-worker runs back to back, in alternating order: their ratio sees the same machine
            order = names if rep % 2 == 0 else [names[0], names[2], names[1]]
            for name in order:
                out, kw = runs[name]
                target = out if rep == 0 else root / f"{out.name}-{rep}"
                total, steady = _run(plan, target, args.episode_fn, **kw)
                totals[name].append(total)
                steadies[name].append(steady)
            t1, t2, td = (totals[n][-1] for n in names)
            print(f"  run {rep + 1}: {', '.join(f'{n} {totals[n][-1]:.2f} s' for n in names)}; "
                  f"2 workers/1 {t1 / t2:.2f}x, dask/process {td / t2:.2f}", flush=True)
        seconds = {name: min(v) for name, v in totals.items()}
        per_episode = {name: min(v) for name, v in steadies.items()}
        for name in runs:
            print(f"  {name:34s} {seconds[name]:7.2f} s  {plan.n_episodes / seconds[name]:9.1f} episodes/s overall, "
                  f"{1 / per_episode[name]:9.1f} episodes/s after start-up (fastest run)")
        drop = ["wall_time", "real_time_factor"]
        tables = [read_results(out).drop_columns(drop) for out, _ in runs.values()]  # Arrow: no Python rows
        identical = all(t.equals(tables[0]) for t in tables[1:])
    p1, p2, d2 = names

    def paired(num: str, den: str, values: dict[str, list[float]]) -> float:
        return float(statistics.median(a / b for a, b in zip(values[num], values[den], strict=True)))

    s1, s2, sd = seconds.values()
    e1, e2, ed = per_episode.values()
    figures = {"episodes": plan.n_episodes, "batch_size": plan.batch_size, "repeat": args.repeat,
               "speedup_2_workers": s1 / s2, "dask_over_process": sd / s2,
               "speedup_2_workers_steady": e1 / e2, "dask_over_process_steady": ed / e2,
               "speedup_2_workers_paired_median": paired(p1, p2, totals),
               "dask_over_process_paired_median": paired(d2, p2, totals),
               "dask_over_process_steady_paired_median": paired(d2, p2, steadies),
               "identical_rows": identical, "seconds": totals, "load_average": os.getloadavg()[0]}
    print(f"2 workers / 1 worker throughput: {s1 / s2:.2f}x overall, {e1 / e2:.2f}x after start-up (fastest runs); "
          f"median of the runs' ratios {figures['speedup_2_workers_paired_median']:.2f}x "
          "(target >= 1.8x on a quiet 2-core machine)")
    print(f"dask / process time (2 workers): {sd / s2:.2f} overall, {ed / e2:.2f} after start-up (fastest runs); "
          f"median of the runs' ratios {figures['dask_over_process_paired_median']:.2f} overall, "
          f"{figures['dask_over_process_steady_paired_median']:.2f} after start-up (target <= 1.10)")
    print(f"identical rows in all runs: {identical}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=1) + "\n")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
