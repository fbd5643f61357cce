"""Planning and sampling cost of the two motion planners (µs), on fresh (uncached) and repeated motions.

Run: PYTHONPATH=. python scripts/bench_motion.py [--n 200] [--rate 500]
The sweep plans the same few motions over and over; the planners memoise, so the "cached" rows are
what a long run mostly pays. "presample" is the cost of sampling one whole 1.5 s motion on the
control grid in one vectorised call, which is how the physics loop should consume a trajectory.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from jahir_sim.robot.kinematics import ik_nearest
from jahir_sim.robot.motion import JointLimits, minjerk_minimum_duration, plan_minjerk, plan_ruckig

_R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # tool axis +x, towards the human


def _pose(p: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = _R
    t[:3, 3] = p
    return t


def _time_us(fn: Callable[[int], object], n: int) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        fn(i)
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="motions per measurement")
    ap.add_argument("--rate", type=float, default=500.0, help="control rate (Hz) for the presample row")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    limits = JointLimits.default()
    home = np.array([0.0, 0.0, np.pi / 2, 0.0, np.pi / 2, 0.0])
    ready_p, hand_p = np.array([0.45, -0.1, 0.55]), np.array([0.65, 0.2, 0.35])
    # fresh motions: jitter both ends by up to 2 cm so nothing is cached
    readies = [_pose(ready_p + rng.uniform(-0.02, 0.02, 3)) for _ in range(args.n)]
    hands = [_pose(hand_p + rng.uniform(-0.02, 0.02, 3)) for _ in range(args.n)]
    q_ready = [ik_nearest(r, home) for r in readies]
    q_hand = [ik_nearest(h, q) for h, q in zip(hands, q_ready, strict=True)]
    n_mj = max(1, args.n // 10)  # a fresh min-jerk path costs ~0.1 s: fewer repetitions
    ts = np.arange(0.0, 1.5, 1.0 / args.rate)

    rows = [
        ("ruckig  plan (fresh)", _time_us(lambda i: plan_ruckig(q_ready[i], q_hand[i], limits, 1.5), args.n)),
        ("ruckig  plan (cached)", _time_us(lambda i: plan_ruckig(q_ready[i], q_hand[i], limits, 1.5), args.n)),
        ("minjerk plan + limit check (fresh path)",
         _time_us(lambda i: plan_minjerk(readies[i], hands[i], 1.5, q_ready[i], limits), n_mj)),
        ("minjerk plan + limit check (cached path, new duration)",
         _time_us(lambda i: plan_minjerk(readies[i], hands[i], 1.4, q_ready[i], limits), n_mj)),
        ("minjerk plan + limit check (cached)",
         _time_us(lambda i: plan_minjerk(readies[i], hands[i], 1.4, q_ready[i], limits), n_mj)),
    ]
    r = plan_ruckig(q_ready[0], q_hand[0], limits, 1.5)
    m = plan_minjerk(readies[0], hands[0], 1.5, q_ready[0], limits)
    rows += [
        ("ruckig  sample, one tick", _time_us(lambda i: r.sample(0.7), args.n)),
        (f"ruckig  presample 1.5 s at {args.rate:g} Hz", _time_us(lambda i: r.sample(ts), args.n)),
        ("minjerk sample, one tick", _time_us(lambda i: m.sample(0.7), args.n)),
        (f"minjerk presample 1.5 s at {args.rate:g} Hz", _time_us(lambda i: m.sample(ts), args.n)),
    ]
    width = max(len(k) for k, _ in rows)
    for k, us in rows:
        print(f"{k:<{width}}  {us:10.1f} µs")
    print(f"nominal delivery: fastest ruckig {plan_ruckig(q_ready[0], q_hand[0], limits).duration:.3f} s, "
          f"fastest minjerk {minjerk_minimum_duration(readies[0], hands[0], limits, q_ready[0]):.3f} s "
          "(default limits; the scheduled delivery takes 1.5 s)")


if __name__ == "__main__":
    main()
