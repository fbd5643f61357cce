"""The second-module table and figure of docs/second-module.md, from the shipped sweep's results.

    jahir-sim sweep sweeps/second_module.toml --out out/second_module
    PYTHONPATH=$PWD python scripts/second_module_report.py out/second_module [--png docs/second_module_cost.png]

Prints (markdown) per cell (tracker noise × pause fraction) each policy's mean cost per step with
its 95 % t-interval, the paired differences online − quantile and quantile − kalman with theirs, and,
re-running the default cell's episodes (the sweep's seeds) in the timing mode for their per-step
records, the distribution of the human's waits and the robot's holds over all steps.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from jahir_sim.sweep import read_results
from jahir_sim.sweep.report import mean_interval

POLICIES = ("kalman", "quantile", "online", "reactive", "oracle")


def _ci(x: np.ndarray) -> str:
    _, mean, lo, hi = mean_interval(x)
    return f"{mean:.3f} [{lo:.3f}, {hi:.3f}]"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--png", default=None)
    args = ap.parse_args()
    rows = read_results(args.out).to_pylist()
    cells: dict[tuple[float, float, str], dict[int, float]] = {}
    seeds: dict[int, int] = {}
    for r in rows:
        assert r["error"] is None, r
        key = (r["tracker.noise"], r["human.pause_fraction"], r["policy"])
        cells.setdefault(key, {})[r["seed_index"]] = r["cost_mean"]
        seeds[r["seed_index"]] = r["seed"]
    noises = sorted({k[0] for k in cells})
    pauses = sorted({k[1] for k in cells})
    cost = {k: np.array([v[i] for i in sorted(v)]) for k, v in cells.items()}
    n = len(next(iter(cost.values())))
    print(f"{n} paired seeds per cell; mean cost per step [95 % t-interval]\n")
    print("| tracker.noise (m) | pause_fraction | " + " | ".join(POLICIES)
          + " | online − quantile | quantile − kalman |")
    print("|---|---|" + "---|" * (len(POLICIES) + 2))
    for p in pauses:
        for z in noises:
            c = {pol: cost[(z, p, pol)] for pol in POLICIES}
            print(f"| {z:g} | {p:g} | " + " | ".join(f"{c[pol].mean():.3f}" for pol in POLICIES)
                  + f" | {_ci(c['online'] - c['quantile'])} | {_ci(c['quantile'] - c['kalman'])} |")
    d = {pol: cost[(0.005, 0.5, pol)] for pol in POLICIES}
    print(f"\ndefaults: online / kalman = {d['online'].mean() / d['kalman'].mean():.3f}; "
          f"kalman {_ci(d['kalman'])}, quantile {_ci(d['quantile'])}, online {_ci(d['online'])}")
    for p in pauses:
        q, o, k = (cost[(0.005, p, pol)].mean() for pol in ("quantile", "online", "kalman"))
        print(f"pause_fraction {p:g}: online gain over quantile {q - o:.3f} ({100 * (q - o) / q:.0f} %), over kalman "
              f"{k - o:.3f} ({100 * (k - o) / k:.0f} %)")
    for z in noises:
        worst = max((cost[(z, p, "online")] - cost[(z, p, "quantile")]).mean() for p in pauses)
        print(f"noise {z:g}: online − quantile, worst pause fraction: {worst:+.4f}")
    blind = [cost[(10.0, p, "online")].mean() / cost[(10.0, p, "quantile")].mean() - 1 for p in pauses]
    print("blind tracker (10 m): online / quantile − 1 = " + ", ".join(f"{b:+.4f}" for b in blind))

    # per-step waits and holds at the defaults: the same episodes, with their step records
    from jahir_sim.episode.timing import _batch_events
    from jahir_sim.scenario import load_scenario

    seed_list = [seeds[i] for i in sorted(seeds)]
    print("\ndefaults, over all steps of the episodes: human wait p50 / p95 / max; robot hold p50 / p95 / p99 / max, "
          "share of holds > 3 s")
    for pol in POLICIES:
        sc = load_scenario(Path(__file__).resolve().parents[1] / "scenarios/policy_kalman.toml", [f"policy={pol}"])
        _, ev = _batch_events(sc, seed_list)
        w, h = ev.human_wait.ravel(), ev.robot_hold.ravel()
        pw, ph = np.percentile(w, [50, 95, 100]), np.percentile(h, [50, 95, 99, 100])
        print(f"  {pol:8s} wait {pw[0]:.2f} / {pw[1]:.2f} / {pw[2]:.2f} s; "
              f"hold {ph[0]:.2f} / {ph[1]:.2f} / {ph[2]:.2f} / "
              f"{ph[3]:.2f} s, {100 * (h > 3).mean():.2f} % > 3 s")

    if args.png:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(11, 3.8), dpi=110)
        FigureCanvasAgg(fig)
        axes = fig.subplots(1, len(pauses), sharey=True)
        for ax, p in zip(np.atleast_1d(axes), pauses, strict=True):
            for pol in POLICIES:
                stats = np.array([mean_interval(cost[(z, p, pol)]) for z in noises])
                (line,) = ax.plot(noises, stats[:, 1], marker="o", label=pol)
                ax.fill_between(noises, stats[:, 2], stats[:, 3], color=line.get_color(), alpha=0.2, linewidth=0)
            ax.set_xscale("log")
            ax.set_xlabel("tracker.noise (m)")
            ax.set_title(f"human.pause_fraction = {p:g}", fontsize=10)
            ax.grid(alpha=0.3)
        np.atleast_1d(axes)[0].set_ylabel("cost per step (wait 1/s, hold 0.25/s)")
        np.atleast_1d(axes)[0].legend(fontsize=8)
        fig.suptitle(f"mean cost per step and 95 % t-interval, {n} paired seeds per point", fontsize=10)
        fig.tight_layout()
        fig.savefig(args.png)
        print(f"\nwrote {args.png}")
    assert math.isfinite(d["online"].mean())


if __name__ == "__main__":
    main()
