"""The robot's planned motions swept at the physics rate, for clearance checks of the planned paths."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np

from jahir_sim.cell import Cell


def swept_poses(cell: Cell, plan: Any, data: mujoco.MjData, substeps: int = 5) -> Iterator[tuple[str, int]]:
    """Put the arm and the fingers of `data` at every pose of the planned motions (`first`, `deliver`,
    `fetch`), `substeps` per 10 ms row (linear between rows: the 2 ms physics steps), run
    `mj_kinematics`, and yield (motion name, row index) for the caller to measure."""
    m, h = cell.model, cell.handles
    size = cell.config.cube_size
    for name in ("first", "deliver", "fetch"):
        table = getattr(plan, name)
        q = np.vstack([table.start[None, :], table.q])
        for j in range(table.ticks):
            for s in np.linspace(1.0 / substeps, 1.0, substeps):
                data.qpos[h.arm_qpos_adr] = q[j] + s * (q[j + 1] - q[j])
                data.qpos[h.finger_qpos_adr] = max(float(table.gripper[j]), size / 2)
                mujoco.mj_kinematics(m, data)
                yield name, j
