"""Helpers shared by the sweep tests (tests/ is on sys.path under pytest)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from jahir_sim.result import SUMMARY_FIELDS

TOY = "jahir_sim.testing.sweep_toy:run_batch"
REPO = Path(__file__).resolve().parents[1]
# The only columns allowed to differ between runs of the same episodes.
TIMING_COLUMNS = ("wall_time", "real_time_factor")


def write_sweep(folder: Path, *, seeds: int = 6, batch: int = 4, noise: str = "[0.5, 2]",
                policies: str = '["kalman", "reactive", "oracle"]', extra_axes: str = "",
                toy: str = "{work = 20}", seed: int = 3, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.write_text(
        f"seeds_per_cell = {seeds}\nseed = {seed}\nbatch_size = {batch}\n"
        f"[base]\nhuman = {{noise_sd = 1.0}}\ntoy = {toy}\n"
        f'[axes]\n"human.noise_sd" = {noise}\npolicy = {policies}\n{extra_axes}'
    )
    return path


def comparable(table: Any) -> list[dict[str, Any]]:
    """Rows without the wall-clock columns, for equality between runs."""
    return table.drop_columns(list(TIMING_COLUMNS)).to_pylist()


def bad_summaries(scenario: dict[str, Any], seeds: list[int], mode: str) -> list[dict[str, Any]]:
    """An EpisodeFn breaking the contract: no summaries for a batch; alone, odd seeds give a
    non-number and even seeds lack `makespan`."""
    if len(seeds) > 1:
        return []
    full: dict[str, Any] = dict.fromkeys(SUMMARY_FIELDS, 0.0)
    if seeds[0] % 2:
        return [{**full, "human_wait_mean": "slow"}]
    del full["makespan"]
    return [full]


def toy_columns(scenario: dict[str, Any], seeds: list[int], mode: str) -> dict[str, Any]:
    """The toy's summaries in the columnar EpisodeFn form (NaN for None); rows must come out equal."""
    from jahir_sim.testing.sweep_toy import run_batch

    rows = run_batch(scenario, seeds, mode)
    return {k: np.array([np.nan if r[k] is None else r[k] for r in rows]) for k in SUMMARY_FIELDS}


def bad_columns(scenario: dict[str, Any], seeds: list[int], mode: str) -> dict[str, Any]:
    """A columnar EpisodeFn breaking the contract: a batch gets one value too few; alone, odd seeds
    give a text column and even seeds a fractional `physics_steps`."""
    n = len(seeds) - 1 if len(seeds) > 1 else 1
    out: dict[str, Any] = {k: np.zeros(n) for k in SUMMARY_FIELDS}
    if len(seeds) == 1 and seeds[0] % 2:
        out["rms_all"] = np.array(["slow"])
    elif len(seeds) == 1:
        out["physics_steps"] = np.array([2.5])
    return out
