"""The control tick is a whole number of physics steps: the one definition of that check.

The scenario refuses a `physics.control_dt` that is not one, the motion plan and the physics runner
check it again for a caller who skips the scenario; each gives its own message.
"""

from __future__ import annotations

__all__ = ["substeps"]

#: How far from a whole number control_dt / timestep may be (floating-point division of decimals).
TOLERANCE = 1e-6


def substeps(control_dt: float, timestep: float) -> int | None:
    """Physics steps per control tick, `control_dt / timestep`, if that is a whole number ≥ 1
    (within `TOLERANCE`); None if it is not."""
    ratio = control_dt / timestep
    n = round(ratio)
    return n if n >= 1 and abs(ratio - n) <= TOLERANCE else None
