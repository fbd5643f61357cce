"""Learn when to hand over: the cross-entropy method over a small linear policy, on the timing-mode
learning environment (`jahir_sim.env.make`), numpy only.

    python scripts/learn_start.py [SCENARIO] [--iterations N] [--population N] [--train-episodes N]
                                  [--eval-seeds N] [--decision-ticks N] [--set k=v …] [--out FILE]

The policy starts the delivery at the first decision tick at which θ · φ(observation) > 0, with

    φ = (u, 1, bolts left unseen, last bolt (1 once every bolt's tray visit is seen), s since the
         last tray visit was seen (on the last bolt, else 0), the step's pace then (s per bolt: when
         the last visit was seen / bolts), return seen, hand's distance from the
         hand-over position (dm), its speed towards it (m/s), robot ready,
         g, c),
    u = (elapsed + arrival − ẑ) / σ_total,
    g = logit(online_probability) − logit(q*)                 clipped to [−10, 10],
    c = logit(online_hold_probability) − logit(1 − hold_risk)  clipped to [−10, 0],

(the second module's probabilities, observations of the environment). θ = (1, 0, …) is the paper's
`kalman` (start when the cube would arrive at ẑ), (1, c₀, 0, …) a quantile rule, and
g + 10·c + 20·(robot ready − 1) > 0 the `online` policy's rule as a linear rule (start once the robot
is ready and P(r, Δ) ≥ q* with the hold cap; exact but where the cap fails by a hair). `--init`
chooses where the search starts: `online` (default: the learned θ is that rule with learned offsets,
in logit units, from the other features) or `kalman`.

The cross-entropy method samples θ ~ N(m, diag s²) (`--population`), scores each by its mean cost
per step on `--train-episodes` training episodes (common to the iteration's candidates, new each
iteration), refits (m, s) to the best `--elite` and repeats. Training seeds are 1_000_000 + i; the
evaluation's held-out seeds 2_000_000 + i (neither overlaps the shipped sweeps' seeds). The table:
each policy's mean cost per step on the held-out seeds (± its standard error), its paired
differences from `kalman` and from `online` (± SE) and its ratio to `online`; `initial` is the θ the
search started from; the baselines are `jahir-sim run --mode timing` with `--set policy=…` (the
environment is that simulation: tests/test_env.py). The learned
parameters and the table go to `--out` (JSON).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from jahir_sim.env import make
from jahir_sim.episode.timing import run_timing_batch
from jahir_sim.errors import InputError
from jahir_sim.scenario import load_scenario

FEATURES = ("u", "bias", "bolts_left", "last_bolt", "since_last_visit", "visit_pace", "return_seen", "hand_distance",
            "hand_approach", "robot_ready", "online_margin", "hold_margin")
LOGIT_CLIP = 10.0
TRAIN_SEED0 = 1_000_000
EVAL_SEED0 = 2_000_000
BASELINES = ("kalman", "quantile", "online")


class Features:
    """φ(observation) (module docstring), with the one thing the policy remembers within a step:
    when the latest tray visit was first seen (`since_last_visit`: s since then, on the last bolt)."""

    def __init__(self, arrival: float, rest: np.ndarray, hold_risk: float) -> None:
        self.arrival, self.rest = arrival, rest
        self.seen, self.t_visit = 0.0, 0.0
        self.logit_cap = _logit(1.0 - hold_risk)

    def __call__(self, obs: dict[str, Any]) -> np.ndarray:
        elapsed, bolts, seen = float(obs["elapsed"]), float(obs["bolts"]), float(obs["bolts_seen"])
        if elapsed == 0.0 or seen < self.seen:  # a new step
            self.seen, self.t_visit = 0.0, 0.0
        if seen > self.seen:
            self.seen, self.t_visit = seen, elapsed
        u = (elapsed + self.arrival - float(obs["z_hat"])) / max(float(obs["sigma_total"]), 1e-6)
        left = bolts - seen
        last = float(left <= 0 < bolts)
        offset = self.rest - obs["hand_position"]
        dist = float(math.sqrt(offset @ offset))
        approach = float(obs["hand_velocity"] @ offset) / max(dist, 1e-6)
        pace = last * self.t_visit / max(bolts, 1.0)  # s per bolt this step, once every visit is seen
        g = min(max(_logit(float(obs["online_probability"])) - _logit(float(obs["online_threshold"])), -LOGIT_CLIP),
                LOGIT_CLIP)
        c = min(max(_logit(float(obs["online_hold_probability"])) - self.logit_cap, -LOGIT_CLIP), 0.0)
        return np.array([u, 1.0, left, last, last * (elapsed - self.t_visit), pace, float(obs["return_seen"]),
                         10 * dist, approach, float(obs["robot_ready"]), g, c])


def _logit(p: float) -> float:
    p = min(max(p, 1e-12), 1.0 - 1e-12)
    return math.log(p / (1.0 - p))


def initial_theta(init: str) -> np.ndarray:
    """Where the search starts: `kalman`'s rule (u > 0) or `online`'s (g + 10·c + 20·(ready − 1) > 0)."""
    theta = np.zeros(len(FEATURES))
    if init == "kalman":
        theta[FEATURES.index("u")] = 1.0
    else:
        theta[FEATURES.index("online_margin")] = 1.0
        theta[FEATURES.index("hold_margin")] = 10.0
        theta[FEATURES.index("robot_ready")] = 20.0
        theta[FEATURES.index("bias")] = -20.0
    return theta


def episode_cost(env: Any, theta: np.ndarray) -> float:
    """One episode with θ: its mean cost per step with a delivery (cost_total / (steps − 1))."""
    phi = Features(env.timing.arrival, env.hand_rest, env.settings.hold_risk)
    ts = env.reset()
    total = 0.0
    while not ts.last():
        ts = env.step(int(phi(ts.observation) @ theta > 0))
        total -= ts.reward
    return total / (env.n_steps - 1)


def mean_cost(env: Any, theta: np.ndarray, seeds: range | list[int]) -> np.ndarray:
    out = np.empty(len(seeds))
    for i, seed in enumerate(seeds):
        env.next_seed = seed
        out[i] = episode_cost(env, theta)
    return out


def cross_entropy(env: Any, iterations: int, population: int, elite: int, episodes: int, rng: np.random.Generator,
                  log: Any = print, init: str = "online") -> np.ndarray:
    mean = initial_theta(init)
    sd = np.full(len(FEATURES), 0.5)
    sd[0] = 0.25
    for it in range(iterations):
        seeds = list(range(TRAIN_SEED0 + it * episodes, TRAIN_SEED0 + (it + 1) * episodes))
        thetas = mean + sd * rng.standard_normal((population, len(FEATURES)))
        thetas[0] = mean  # the incumbent is always scored too
        scores = np.array([mean_cost(env, th, seeds).mean() for th in thetas])
        best = thetas[np.argsort(scores)[:elite]]
        mean, sd = best.mean(axis=0), best.std(axis=0) + 0.02
        log(f"iteration {it + 1}/{iterations}: best {scores.min():.4f}, incumbent {scores[0]:.4f} cost/step")
    return mean


def paired(x: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    d = x - ref
    return float(d.mean()), float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else math.nan


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default=str(Path(__file__).resolve().parents[1] / "scenarios/nominal.toml"))
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--elite", type=int, default=4)
    ap.add_argument("--train-episodes", type=int, default=16)
    ap.add_argument("--eval-seeds", type=int, default=200)
    ap.add_argument("--decision-ticks", type=int, default=5)
    ap.add_argument("--init", choices=("online", "kalman"), default="online",
                    help="the rule the search starts from (its θ is scored on the held-out seeds too, as `initial`)")
    ap.add_argument("--seed", type=int, default=0, help="the cross-entropy method's own random stream")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    ap.add_argument("--out", default="out/learn_start.json")
    args = ap.parse_args(argv)
    for name in ("iterations", "population", "train_episodes", "eval_seeds", "decision_ticks"):
        if getattr(args, name) < 1:
            print(f"error: --{name.replace('_', '-')}: must be ≥ 1 (got {getattr(args, name)})", file=sys.stderr)
            return 2
    if not 1 <= args.elite <= args.population:
        print(f"error: --elite: must be in [1, --population] (got {args.elite})", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario, args.set)
        env = make(scenario, decision_ticks=args.decision_ticks)
    except (InputError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    theta = cross_entropy(env, args.iterations, args.population, args.elite, args.train_episodes,
                          np.random.default_rng(args.seed), log=lambda s: print(s, file=sys.stderr), init=args.init)
    t_train = time.perf_counter() - t0
    seeds = list(range(EVAL_SEED0, EVAL_SEED0 + args.eval_seeds))
    costs = {"learned": mean_cost(env, theta, seeds), "initial": mean_cost(env, initial_theta(args.init), seeds)}
    for name in BASELINES:
        sc = load_scenario(args.scenario, [*args.set, f"policy={name}"])
        costs[name] = np.array([r.summary["cost_mean"] for r in run_timing_batch(sc, seeds)])
    ref = costs["kalman"]
    rows = []
    print(f"mean cost per step on {len(seeds)} held-out seeds ({scenario.name}; decision every "
          f"{env.decision_dt:.2f} s; trained in {t_train:.0f} s):\n")
    print("| policy | mean cost per step | ± SE | paired − kalman | ± SE | paired − online | ± SE | / online |")
    print("|---|---|---|---|---|---|---|---|")
    for name, c in costs.items():
        diff, se = paired(c, ref)
        d_on, se_on = paired(c, costs["online"])
        rows.append({"policy": name, "mean": float(c.mean()), "se": float(c.std(ddof=1) / math.sqrt(c.size))
                     if c.size > 1 else math.nan, "minus_kalman": diff, "minus_kalman_se": se,
                     "minus_online": d_on, "minus_online_se": se_on,
                     "over_online": float(c.mean() / costs["online"].mean())})
        print(f"| {name} | {c.mean():.4f} | {rows[-1]['se']:.4f} | {diff:+.4f} | {se:.4f} | {d_on:+.4f} | {se_on:.4f} "
              f"| {rows[-1]['over_online']:.3f} |")
    ratio = float(costs["learned"].mean() / costs["online"].mean())
    print(f"\nlearned / online = {ratio:.3f} (target ≤ 1.05); θ = "
          + ", ".join(f"{f} {v:+.3f}" for f, v in zip(FEATURES, theta, strict=True)))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "scenario": args.scenario, "overrides": args.set, "decision_ticks": args.decision_ticks,
        "features": list(FEATURES), "theta": theta.tolist(), "train_seconds": t_train,
        "eval_seeds": [seeds[0], seeds[-1]], "table": rows, "learned_over_online": ratio,
        "settings": {k: getattr(args, k)
                     for k in ("iterations", "population", "elite", "train_episodes", "seed", "init")},
    }, indent=2))
    print(f"parameters and table: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
