"""The JAHIR cell as MuJoCo model: config, builder, handles. See docs/cell-and-motion.md, "The cell".

The configuration (`CellConfig`, `CubeConfig`, a pydantic schema) is imported at once; the builder and
the handles, which load MuJoCo, on first use (PEP 562), so the scenario schema can take its cell
options' bounds from `CellConfig` without loading MuJoCo.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from jahir_sim.cell.config import DEFAULT_BOLTS, CellConfig, CubeConfig

if TYPE_CHECKING:
    from jahir_sim.cell.builder import Cell, build_cell, build_spec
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

_LAZY = {"Cell": "builder", "build_cell": "builder", "build_spec": "builder",
         "GRIPPER_CLOSED": "handles", "GRIPPER_OPEN": "handles", "CellHandles": "handles"}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'jahir_sim.cell' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"jahir_sim.cell.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
