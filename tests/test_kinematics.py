"""DH forward kinematics against the published facts of the RV-6SL."""

from __future__ import annotations

import numpy as np

from jahir_sim.robot.kinematics import LOWER, RV6SL, UPPER, forward_kinematics


def test_zero_pose_matches_published_flange_position() -> None:
    pose = forward_kinematics(np.zeros(6))
    np.testing.assert_allclose(pose[:3, 3], [-0.015, 0.0, 1.240], atol=1e-12)
    np.testing.assert_allclose(pose[:3, :3], np.eye(3), atol=1e-12)


def test_batched_equals_looped() -> None:
    rng = np.random.default_rng(0)
    q = rng.uniform(LOWER, UPPER, size=(7, 6))
    batched = forward_kinematics(q)
    for i in range(len(q)):
        np.testing.assert_allclose(batched[i], forward_kinematics(q[i]), atol=1e-15)


def test_limits_are_the_published_ones_in_radians() -> None:
    np.testing.assert_allclose(np.rad2deg(LOWER), [-170, -92, -129, -160, -120, -360])
    np.testing.assert_allclose(np.rad2deg(UPPER), [170, 135, 166, 160, 120, 360])
    assert len(RV6SL) == 6
