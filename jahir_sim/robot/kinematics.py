"""Mitsubishi RV-6SL kinematics from its published standard DH table (shared/design/RV6SL.md).

Joint i maps frame i-1 to frame i as Rot_z(q_i + theta_i) · Trans_z(d_i) · Trans_x(a_i) · Rot_x(alpha_i).
Frame 0 is the robot base (mounting surface, z up), frame 6 the flange. Pure numpy: no MuJoCo here,
so the same code serves the MJCF builder, the tests and the timing-only mode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["RV6SL", "DHJoint", "dh_transform", "forward_kinematics", "joint_frames"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DHJoint:
    """One row of the standard DH table, limits and speed (SI units: m, rad, rad/s)."""

    d: float
    theta: float
    a: float
    alpha: float
    lower: float
    upper: float
    max_speed: float


def _deg(x: float) -> float:
    return float(np.deg2rad(x))


# The published table. Angles are converted to radians once, here.
RV6SL: tuple[DHJoint, ...] = (
    DHJoint(0.350, 0.0, 0.085, _deg(-90), _deg(-170), _deg(170), _deg(250)),
    DHJoint(0.0, _deg(-90), 0.380, 0.0, _deg(-92), _deg(135), _deg(267)),
    DHJoint(0.0, _deg(-90), 0.100, _deg(-90), _deg(-129), _deg(166), _deg(267)),
    DHJoint(0.425, 0.0, 0.0, _deg(90), _deg(-160), _deg(160), _deg(352)),
    DHJoint(0.0, _deg(180), 0.0, _deg(90), _deg(-120), _deg(120), _deg(450)),
    DHJoint(0.085, 0.0, 0.0, 0.0, _deg(-360), _deg(360), _deg(660)),
)

LOWER: FloatArray = np.array([j.lower for j in RV6SL])
UPPER: FloatArray = np.array([j.upper for j in RV6SL])
MAX_SPEED: FloatArray = np.array([j.max_speed for j in RV6SL])


def dh_transform(q: FloatArray | float, joint: DHJoint) -> FloatArray:
    """Homogeneous transform(s) of one DH row; `q` may be a scalar or an array (batch shape B).

    Returns an array of shape (*B, 4, 4).
    """
    q = np.asarray(q, dtype=np.float64)
    th = q + joint.theta
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(joint.alpha), np.sin(joint.alpha)
    out = np.zeros((*q.shape, 4, 4))
    out[..., 0, 0] = ct
    out[..., 0, 1] = -st * ca
    out[..., 0, 2] = st * sa
    out[..., 0, 3] = joint.a * ct
    out[..., 1, 0] = st
    out[..., 1, 1] = ct * ca
    out[..., 1, 2] = -ct * sa
    out[..., 1, 3] = joint.a * st
    out[..., 2, 1] = sa
    out[..., 2, 2] = ca
    out[..., 2, 3] = joint.d
    out[..., 3, 3] = 1.0
    return out


def joint_frames(q: FloatArray, table: tuple[DHJoint, ...] = RV6SL) -> FloatArray:
    """Poses of frames 1..6 in frame 0 for joint vector(s) q of shape (*B, 6): shape (*B, 6, 4, 4)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1] != len(table):
        raise ValueError(f"expected {len(table)} joint values in the last axis, got shape {q.shape}")
    frames = np.empty((*q.shape[:-1], len(table), 4, 4))
    t = np.broadcast_to(np.eye(4), (*q.shape[:-1], 4, 4))
    for i, joint in enumerate(table):
        t = t @ dh_transform(q[..., i], joint)
        frames[..., i, :, :] = t
    return frames


def forward_kinematics(q: FloatArray, table: tuple[DHJoint, ...] = RV6SL) -> FloatArray:
    """Flange pose (frame 6) in the base frame for q of shape (*B, 6): shape (*B, 4, 4)."""
    return joint_frames(q, table)[..., -1, :, :]
