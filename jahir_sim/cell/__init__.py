"""The JAHIR cell as MuJoCo model: config, builder, handles. See docs/cell-and-motion.md, "The cell"."""

from __future__ import annotations

from jahir_sim.cell.builder import Cell, build_cell, build_spec
from jahir_sim.cell.config import DEFAULT_BOLTS, CellConfig, CubeConfig
from jahir_sim.cell.handles import GRIPPER_CLOSED, GRIPPER_OPEN, CellHandles

__all__ = [
    "DEFAULT_BOLTS",
    "GRIPPER_CLOSED",
    "GRIPPER_OPEN",
    "Cell",
    "CellConfig",
    "CellHandles",
    "CubeConfig",
    "build_cell",
    "build_spec",
]
