"""`jahir-sim fit` / `predict` cost against the number of subjects: grouped rows (one sort) against the
old per-subject scan of all rows, measured in one run.

    PYTHONPATH=. python scripts/bench_fit.py [--subjects 1000,4000,33334] [--csv]

Each cohort has 30 rows per subject (6 trials × 5 steps), so 33,334 subjects are 1 million rows (the
issue's case). `fit_params` is timed as it is now; `scan` times the loop the old code ran (for every
subject, `subj == s` over all rows, and `np.flatnonzero` likewise in `read_csv`'s check and
`predict`), which grows with subjects × rows. With `--csv` the whole `jahir-sim fit` (reading the
CSV included) is timed too. Prints measured figures only; nothing is asserted.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from jahir_sim.cli import main as cli
from jahir_sim.dataset import group_rows, write_csv
from jahir_sim.human.durations import load_preset, sample_cohort
from jahir_sim.timing.fit import fit_params


def _old_scan(subject: np.ndarray) -> int:
    """The old grouping: one comparison of all rows per subject (what fit, read_csv, predict did)."""
    _, idx = np.unique(subject, return_index=True)
    n = 0
    for s in [subject[i] for i in sorted(idx)]:
        n += int(np.flatnonzero(subject == s).size)
    return n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", default="1000,4000,16000,33334")
    parser.add_argument("--csv", action="store_true", help="also time `jahir-sim fit` on a written CSV")
    args = parser.parse_args()
    preset = load_preset("paper")
    for n in (int(v) for v in args.subjects.split(",")):
        cohort = sample_cohort(preset.population, n, 6, 5, np.random.default_rng(0))
        t = cohort.to_table()
        start = time.perf_counter()
        group_rows(t.subject)
        grouped = time.perf_counter() - start
        start = time.perf_counter()
        fit_params(t.subject, t.trial, t.bolts, t.duration)
        fit = time.perf_counter() - start
        start = time.perf_counter()
        _old_scan(t.subject)
        scan = time.perf_counter() - start
        line = (f"{n:>6} subjects, {len(t):>8} rows: fit_params {fit:7.2f} s (grouping {grouped * 1e3:6.1f} ms); "
                f"old per-subject scan alone {scan:7.2f} s")
        if args.csv:
            with tempfile.TemporaryDirectory() as tmp:
                data, out = Path(tmp) / "d.csv", Path(tmp) / "p.json"
                write_csv(data, t)
                start = time.perf_counter()
                cli(["fit", str(data), "--out", str(out)])
                line += f"; jahir-sim fit {time.perf_counter() - start:7.2f} s"
        print(line, flush=True)


if __name__ == "__main__":
    main()
