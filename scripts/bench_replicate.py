"""Benchmark: the vectorised generator against the step-by-step loop, and `replicate` on 100 cohorts.

    PYTHONPATH=$PWD python scripts/bench_replicate.py

Prints measured times and the batch/loop ratio (target: 100 cohorts of the paper preset, in-sample and
leave-one-subject-out, in well under a minute).
"""

from __future__ import annotations

import time

import numpy as np

from jahir_sim.human.durations import load_preset, sample_cohort, sample_tower
from jahir_sim.replicate import replicate


def main() -> None:
    preset = load_preset("paper")
    pop = preset.population
    n = 100_000
    t0 = time.perf_counter()
    sample_cohort(pop, n, 6, 5, np.random.default_rng(0))
    t_batch = time.perf_counter() - t0

    n_loop = 2_000
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(n_loop):
        subject = pop.sample_subject(rng)
        for _ in range(6):
            for u in sample_tower(rng, 5, pop.bolt_min, pop.bolt_max):
                subject.next_duration(float(u), rng)
    t_loop = (time.perf_counter() - t0) * n / n_loop
    print(f"sample_cohort, {n} subjects × 30 steps: {t_batch:.3f} s "
          f"(step-by-step loop, extrapolated: {t_loop:.1f} s; ratio {t_loop / t_batch:.0f}×)")

    for loso in (False, True):
        t0 = time.perf_counter()
        replicate(preset, 100, seed=1, loso=loso)
        print(f"replicate, 100 cohorts{' + LOSO' if loso else ''}: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
