"""Shared helpers of the tests/test_cell_*.py files (jerk-limited trajectories, rollout checks)."""

from __future__ import annotations

import mujoco
import numpy as np
import ruckig
from numpy.typing import NDArray

from jahir_sim.robot.kinematics import MAX_SPEED

FloatArray = NDArray[np.float64]


def jerk_limited(
    q0: FloatArray, q1: FloatArray, duration: float, speed_scale: float = 0.6
) -> ruckig.Trajectory:
    """Ruckig rest-to-rest trajectory q0 → q1 lasting `duration` s (at least), joint speeds ≤ scale · published.

    Acceleration limit 4 · v_max (reached in 0.1 s of jerk), as a handover motion would use.
    """
    v_max = MAX_SPEED * speed_scale
    inp = ruckig.InputParameter(6)
    inp.current_position, inp.target_position = list(q0), list(q1)
    inp.current_velocity = inp.current_acceleration = [0.0] * 6
    inp.target_velocity = inp.target_acceleration = [0.0] * 6
    inp.max_velocity = list(v_max)
    inp.max_acceleration = list(4.0 * v_max)
    inp.max_jerk = list(40.0 * v_max)
    inp.minimum_duration = duration
    traj = ruckig.Trajectory(6)
    result = ruckig.Ruckig(6).calculate(inp, traj)
    assert result == ruckig.Result.Working, result
    return traj


def sample(traj: ruckig.Trajectory, t: float) -> tuple[FloatArray, FloatArray]:
    """Position and velocity of `traj` at time t (clamped to its duration)."""
    p, v, _ = traj.at_time(min(max(t, 0.0), traj.duration))
    return np.asarray(p), np.asarray(v)


def warnings_of(data: mujoco.MjData) -> dict[str, int]:
    """Non-zero MuJoCo warning counters by name."""
    return {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number}


def max_penetration(data: mujoco.MjData) -> float:
    """Deepest contact penetration in m (0 if no contact)."""
    if data.ncon == 0:
        return 0.0
    return float(max(0.0, -data.contact.dist[: data.ncon].min()))
