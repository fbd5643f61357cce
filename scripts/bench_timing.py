"""Timing-only mode throughput: episodes per second of `run_batch` (what a sweep calls), per batch size.

    PYTHONPATH=. python scripts/bench_timing.py [--episodes 20000]

Prints measured figures only; targets are compared in docs/benchmarks.md, never asserted in tests.
"""

from __future__ import annotations

import argparse
import time

from jahir_sim.episode import run_batch
from jahir_sim.scenario import scenario_from_dict


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20000)
    args = parser.parse_args()
    data = scenario_from_dict({}).to_dict()
    run_batch(data, [0], "timing")  # warm up: imports, the timer's default fit (cached per process)
    for batch in (1, 10, 100, 1000, 10000):
        n = max(batch, min(args.episodes, batch * 200))
        seeds = list(range(n))
        start = time.perf_counter()
        for i in range(0, n, batch):
            run_batch(data, seeds[i : i + batch], "timing")
        wall = time.perf_counter() - start
        print(f"batch {batch:>6}: {n / wall:>10.0f} episodes/s ({wall / n * 1e6:.1f} µs per episode, {n} episodes)")


if __name__ == "__main__":
    main()
