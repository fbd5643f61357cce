"""Numeric inverse kinematics for the RV-6SL (damped least squares on the DH forward kinematics).

Pure numpy, no MuJoCo. Used to place the arm at cell sites (home pose, hand-over pose) in the scene
builder and the tests. A closed-form solver (spherical wrist) can replace it; the signature is the
contract: target flange pose in the base frame in, joint vector within limits out.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from jahir_sim.robot.kinematics import LOWER, UPPER, forward_kinematics

__all__ = ["pose_error", "solve_ik"]

FloatArray = NDArray[np.float64]


def pose_error(current: FloatArray, target: FloatArray) -> FloatArray:
    """6-vector (position error in m, rotation error as axis·angle in rad) from `current` to `target`."""
    dp = target[:3, 3] - current[:3, 3]
    r = target[:3, :3] @ current[:3, :3].T
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    s = np.linalg.norm(axis)
    if s < 1e-9:
        # angle ≈ 0 (or π, which the damped iteration leaves by itself)
        rot = 0.5 * axis
    else:
        rot = axis / s * angle
    return np.concatenate([dp, rot])


def _jacobian(q: FloatArray, target: FloatArray, err: FloatArray) -> FloatArray:
    """J = -d err / dq by forward differences (err decreases along J⁺ err)."""
    eps = 1e-7
    jac = np.empty((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = eps
        jac[:, i] = (err - pose_error(forward_kinematics(q + dq), target)) / eps
    return jac


def _levenberg_marquardt(target: FloatArray, q: FloatArray, max_iter: int, tol: float) -> tuple[FloatArray, FloatArray]:
    err = pose_error(forward_kinematics(q), target)
    cost = float(err @ err)
    lam = 1e-3
    for _ in range(max_iter):
        if cost < tol:
            break
        jac = _jacobian(q, target, err)
        # λ scaled by the diagonal (Marquardt) keeps the system regular in the wrist singularity
        jtj = jac.T @ jac
        step = np.linalg.solve(jtj + lam * (np.diag(np.diag(jtj)) + 1e-9 * np.eye(6)), jac.T @ err)
        step *= min(1.0, 0.5 / max(float(np.abs(step).max()), 1e-12))  # at most 0.5 rad per joint per step
        q_new = np.clip(q + step, LOWER, UPPER)
        err_new = pose_error(forward_kinematics(q_new), target)
        cost_new = float(err_new @ err_new)
        if cost_new < cost:
            q, err, cost = q_new, err_new, cost_new
            lam = max(lam / 3.0, 1e-9)
        else:
            lam *= 4.0
            if lam > 1e6:
                break
    return q, err


def solve_ik(
    target: FloatArray,
    q0: FloatArray,
    *,
    max_iter: int = 300,
    tol: float = 1e-14,
) -> FloatArray:
    """Joint vector whose flange pose (base frame) equals `target` (4×4), starting from `q0`.

    Levenberg–Marquardt with adaptive damping; if it stalls (e.g. started in the wrist singularity
    q5 = 0) it restarts from q0 with the wrist bent either way.

    Args:
        target: desired flange pose in the robot base frame (DH frame 0), shape (4, 4).
        q0: initial guess, shape (6,); the solution found is usually the one nearest to it.
        max_iter: iteration cap per start.
        tol: squared error norm (m², rad²) at which to stop.

    Returns:
        q within the joint limits.

    Raises:
        ValueError: if the target is not reached within 0.1 mm / 0.01° (unreachable or outside the
            limits); try another `q0` (e.g. the other elbow or wrist configuration) or move the target.
    """
    q0 = np.clip(np.asarray(q0, dtype=np.float64), LOWER, UPPER)
    best_q, best_err = q0, np.full(6, np.inf)
    for bend in (0.0, 0.7, -0.7):
        start = q0.copy()
        start[4] = np.clip(start[4] + bend, LOWER[4], UPPER[4])
        q, err = _levenberg_marquardt(target, start, max_iter, tol)
        if np.linalg.norm(err[:3]) <= 1e-4 and np.linalg.norm(err[3:]) <= np.deg2rad(0.01):
            return q
        if float(err @ err) < float(best_err @ best_err):
            best_q, best_err = q, err
    raise ValueError(
        f"IK did not reach the target: position error {np.linalg.norm(best_err[:3]) * 1000:.2f} mm, "
        f"rotation error {np.rad2deg(np.linalg.norm(best_err[3:])):.3f} deg (best q {np.round(best_q, 3).tolist()}); "
        "try another q0 or a reachable target"
    )
