"""Step cost of the nominal cell with contacts vs the same cell with contacts disabled (one run).

    PYTHONPATH=. python scripts/bench_cell.py [--steps 5000] [--repeats 5]

The nominal scene: default CellConfig (6 cubes queued on the slide), the arm following a sinusoidal
joint reference around its home pose (so it is never asleep), gripper open. Each variant is timed
`repeats` times, interleaved, and the best time per step is reported (least disturbed by the other
processes on the machine). Also shown, for context: the same scene without sleeping and with all
6 cubes stacked in the tower.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from jahir_sim.cell import CellConfig, build_cell


def _time_steps(model: mujoco.MjModel, data: mujoco.MjData, q_home: np.ndarray, act: np.ndarray, steps: int) -> float:
    t0 = time.perf_counter()
    for i in range(steps):
        data.ctrl[act] = q_home + 0.2 * np.sin(0.002 * i + np.arange(6))
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / steps


def bench(config: CellConfig, steps: int, repeats: int) -> tuple[float, float, int]:
    """Best µs/step with contacts, without contacts, and the mean number of contacts."""
    cell = build_cell(config)
    h = cell.handles
    best = {True: np.inf, False: np.inf}
    ncon = 0
    for _ in range(repeats):
        for contacts in (True, False):
            model = cell.model
            model.opt.disableflags = 0 if contacts else int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
            data = cell.make_data()
            q_home = h.arm_q(data)
            # settle first (cubes come to rest / fall asleep), then time
            _time_steps(model, data, q_home, h.arm_actuator_ids, 500)
            best[contacts] = min(best[contacts], _time_steps(model, data, q_home, h.arm_actuator_ids, steps))
            if contacts:
                ncon = data.ncon
    cell.model.opt.disableflags = 0
    return best[True] * 1e6, best[False] * 1e6, ncon


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    variants = {
        "nominal (6 cubes on slide, sleep on)": CellConfig(),
        "6 cubes on slide, sleep off": CellConfig(sleep=False),
        "6-cube tower, sleep on": CellConfig(tower_cubes=6),
        "6-cube tower, sleep off": CellConfig(tower_cubes=6, sleep=False),
    }
    print(f"{'scene':40s} {'contacts µs/step':>17s} {'no contacts':>12s} {'ratio':>6s} {'ncon':>5s}")
    for name, cfg in variants.items():
        with_c, without_c, ncon = bench(cfg, args.steps, args.repeats)
        print(f"{name:40s} {with_c:17.1f} {without_c:12.1f} {with_c / without_c:6.2f} {ncon:5d}")


if __name__ == "__main__":
    main()
