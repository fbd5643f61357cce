"""Calibrate the `paper` preset: population parameters whose cohorts give the paper's statistics.

    PYTHONPATH=$PWD python scripts/calibrate.py            # writes jahir_sim/presets/paper.json

The objective is Σ over the paper's 8 statistics of (mean over cohorts / paper value − 1)², the
statistics computed exactly as `jahir-sim replicate` does (in-sample fit + filter). The cohorts
are drawn ONCE as blocks of uniforms (common random numbers) and only transformed with each trial
parameter set, so the objective is a deterministic, nearly smooth function of the parameters; it
is minimised by Nelder–Mead (in stages: one on 60 cohorts, then a refinement on 120) over
unconstrained transforms (log for spreads and amplitudes, 0.9·tanh for
the correlation). Parameters not in FREE keep the values in
FIXED. The result is then checked on fresh cohorts (another seed), and the preset JSON records the
settings, the objective, and the values achieved in both runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize

from jahir_sim.human.durations import Population, cohort_from_uniforms, uniforms_per_subject_block
from jahir_sim.replicate import PAPER, STATISTICS, evaluate

N_SUBJECTS, N_TRIALS, N_STEPS = 23, 6, 5

# Held fixed (choices, not fitted): the paper saw no strategy changes; spreads of the per-subject
# learning amplitude and noise are shape choices; disturbances are held at a modest rate and size
# (the paper removed the subjects with huge outliers). Left free, the optimiser turned the
# disturbances into the main source of residual variance (noise sd 0.66 s, 1 % of steps +12 s
# median), fitting the particular rare events of its common random numbers rather than the
# population: fresh cohorts then scattered widely (Kalman RMS per cohort 1.7–4.3 s).
FIXED: dict[str, Any] = {
    "noise_sd_spread": 0.3,
    "learning_spread": 0.5,
    "disturbance_rate": 0.01,
    "disturbance_median": 4.0,
    "disturbance_sigma": 0.6,
    "strategy_change_rate": 0.0,
    "bolt_min": 1,
    "bolt_max": 5,
    "min_duration": 0.5,
}
# Fitted: name → (transform, starting value). The correlation is kept within ±0.9 (0.9·tanh): at
# ±1 all subjects' lines would cross in one point, a degenerate population the optimiser drifts to.
FREE: dict[str, tuple[str, float]] = {
    "offset_mean": ("id", 3.7),
    "slope_mean": ("log", 2.2),
    "offset_sd": ("log", 2.4),
    "slope_sd": ("log", 0.6),
    "correlation": ("tanh", -0.85),
    "noise_sd": ("log", 1.4),
    "learning_amplitude": ("log", 6.7),
    "learning_decay": ("log", 4.3),
}
CORRELATION_BOUND = 0.9


def to_free(name: str, value: float) -> float:
    kind = FREE[name][0]
    if kind == "log":
        return float(np.log(value))
    if kind == "logit":
        return float(np.log(value / (1.0 - value)))
    if kind == "tanh":
        return float(np.arctanh(value / CORRELATION_BOUND))
    return value


def from_free(vector: np.ndarray) -> dict[str, float]:
    out: dict[str, float] = {}
    for (name, (kind, _)), v in zip(FREE.items(), vector, strict=True):
        if kind == "log":
            out[name] = float(np.exp(v))
        elif kind == "logit":
            out[name] = float(1.0 / (1.0 + np.exp(-v)))
        elif kind == "tanh":
            out[name] = float(CORRELATION_BOUND * np.tanh(v))
        else:
            out[name] = float(v)
    return out


def statistics(pop: Population, uniforms: np.ndarray, n_cohorts: int) -> dict[str, float]:
    cohorts = cohort_from_uniforms(pop, uniforms, N_TRIALS, N_STEPS)
    stats, _, _ = evaluate(cohorts, n_cohorts, loso=False)
    return {name: float(np.mean(stats[name])) for name in STATISTICS}


def objective_of(stats: dict[str, float]) -> float:
    return float(sum((stats[k] / PAPER[k] - 1.0) ** 2 for k in STATISTICS))


def parse_stages(text: str) -> list[tuple[int, int]]:
    """"40:1500,80:2500" → [(40, 1500), (80, 2500)]: (cohorts, Nelder–Mead evaluations) per stage."""
    stages = []
    for part in text.split(","):
        cohorts, maxfev = part.split(":")
        stages.append((int(cohorts), int(maxfev)))
    return stages


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", default="60:1200,120:1000",
                    help="COHORTS:EVALUATIONS[,...]: Nelder–Mead runs in turn, each starting where the last "
                    "stopped, each on its own common random numbers (the first COHORTS cohorts of --seed)")
    ap.add_argument("--seed", type=int, default=20260101, help="seed of the common random numbers")
    ap.add_argument("--check-cohorts", type=int, default=200, help="fresh cohorts for the check")
    ap.add_argument("--check-seed", type=int, default=99)
    ap.add_argument("--out", type=Path, default=Path("jahir_sim/presets/paper.json"))
    ap.add_argument("--start", type=Path, default=None,
                    help="take the starting values of the free parameters from this preset JSON "
                    "(default: the built-in start in FREE)")
    args = ap.parse_args()
    stages = parse_stages(args.stages)
    start_values = {name: v for name, (_, v) in FREE.items()}
    if args.start is not None:
        population = json.loads(args.start.read_text())["population"]
        start_values = {name: float(population[name]) for name in FREE}
    first_start = dict(start_values)

    width = uniforms_per_subject_block(N_TRIALS, N_STEPS)
    t0 = time.perf_counter()
    history = []
    for n_cohorts, maxfev in stages:
        uniforms = np.random.default_rng(args.seed).random((n_cohorts * N_SUBJECTS, width))
        start = np.array([to_free(n, v) for n, v in start_values.items()])
        calls = 0

        def objective(vector: np.ndarray, uniforms: np.ndarray = uniforms, n_cohorts: int = n_cohorts) -> float:
            nonlocal calls
            calls += 1
            pop = Population(**FIXED, **from_free(vector))
            value = objective_of(statistics(pop, uniforms, n_cohorts))
            if calls % 100 == 0:
                print(f"  {calls:5d} evaluations, {time.perf_counter() - t0:6.1f} s, objective {value:.3e}",
                      flush=True)
            return value

        print(f"stage: {n_cohorts} cohorts, up to {maxfev} evaluations", flush=True)
        res = minimize(
            objective, start, method="Nelder-Mead",
            options={"maxfev": maxfev, "xatol": 1e-4, "fatol": 1e-7, "adaptive": True},
        )
        start_values = from_free(res.x)
        history.append({"cohorts": n_cohorts, "maxfev": maxfev, "evaluations": int(res.nfev),
                        "objective_value": float(res.fun), "message": str(res.message)})
        print(f"  → objective {res.fun:.3e} after {res.nfev} evaluations ({res.message})", flush=True)
    elapsed = time.perf_counter() - t0
    pop = Population(**FIXED, **start_values)
    achieved = statistics(pop, uniforms, n_cohorts)
    check_u = np.random.default_rng(args.check_seed).random((args.check_cohorts * N_SUBJECTS, width))
    check = statistics(pop, check_u, args.check_cohorts)

    print(f"calibration took {elapsed:.0f} s")
    print(f"{'statistic':30} {'paper':>8} {'calibration':>12} {'check':>8}")
    for k in STATISTICS:
        print(f"{k:30} {PAPER[k]:8.4g} {achieved[k]:12.4g} {check[k]:8.4g}  ({check[k] / PAPER[k] - 1:+.1%})")
    preset = {
        "name": "paper",
        "description": (
            "23 subjects × 6 towers × 5 steps, population calibrated by scripts/calibrate.py so that "
            "the paper's section-4 statistics come out (in-sample, as the paper evaluated)"
        ),
        "n_subjects": N_SUBJECTS,
        "n_trials": N_TRIALS,
        "n_steps": N_STEPS,
        "population": pop.model_dump(),
        "calibration": {
            "script": "scripts/calibrate.py",
            "objective": "sum over statistics of (mean over cohorts / paper − 1)^2",
            "method": "scipy.optimize.minimize Nelder-Mead (adaptive), common random numbers",
            "command": "PYTHONPATH=$PWD python scripts/calibrate.py",
            "stages": history,
            "seed": args.seed,
            "seconds": round(elapsed, 1),
            "fixed": FIXED,
            "free": {name: kind for name, (kind, _) in FREE.items()},
            "start": first_start,
            "start_from": str(args.start) if args.start is not None else "built-in",
            "objective_value": history[-1]["objective_value"],
            "paper": PAPER,
            "achieved": {"cohorts": n_cohorts, "seed": args.seed, "values": achieved},
            "check": {"cohorts": args.check_cohorts, "seed": args.check_seed, "values": check},
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(preset, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
