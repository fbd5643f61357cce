"""Closed-form inverse kinematics and the geometric Jacobian of the RV-6SL against the DH forward kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from jahir_sim.robot.kinematics import (
    LOWER,
    RV6SL,
    UPPER,
    UnreachableError,
    forward_kinematics,
    geometric_jacobian,
    ik_candidates,
    ik_nearest,
    inverse_kinematics,
)

# Away from singularities: |sin j5| large (wrist), wrist centre off the J1 axis (shoulder), elbow bent.
_A2, _L3 = RV6SL[1].a, float(np.hypot(RV6SL[2].a, RV6SL[3].d))


def _rotation_angle(r: np.ndarray) -> float:
    """Angle of a rotation matrix, accurate near 0 (arccos of the trace alone resolves only ~1e-8 rad)."""
    sin_th = np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    return float(np.arctan2(sin_th, (np.trace(r) - 1.0) / 2.0))


def _regular_samples(n: int, seed: int) -> np.ndarray:
    """Random joint vectors within limits, at least 0.1 rad-ish away from the three singularities."""
    rng = np.random.default_rng(seed)
    out: list[np.ndarray] = []
    while len(out) < n:
        q = rng.uniform(LOWER, UPPER)
        t = forward_kinematics(q)
        pw = t[:3, 3] - RV6SL[5].d * t[:3, 2]
        elbow = q[2] + RV6SL[2].theta + np.arctan2(RV6SL[3].d, RV6SL[2].a)  # γ = φ3 + β
        if abs(np.sin(q[4])) > 0.1 and np.hypot(pw[0], pw[1]) > 0.05 and abs(np.sin(elbow)) > 0.1:
            out.append(q)
    return np.array(out)


def test_every_solution_reproduces_the_pose_and_respects_limits() -> None:
    qs = _regular_samples(250, seed=1)
    checked = 0
    for q in qs:
        target = forward_kinematics(q)
        sols = inverse_kinematics(target)
        assert 1 <= len(sols) <= 16
        assert np.all(sols >= LOWER) and np.all(sols <= UPPER)
        for s in sols:
            t = forward_kinematics(s)
            assert np.linalg.norm(t[:3, 3] - target[:3, 3]) < 1e-6
            assert _rotation_angle(t[:3, :3].T @ target[:3, :3]) < 1e-6
            checked += 1
        # the generating joint vector is one of the solutions
        assert np.min(np.max(np.abs(sols - q), axis=1)) < 1e-9
    assert checked >= 250


def test_unfiltered_random_poses_batched() -> None:
    """Also near singularities: every valid candidate of 2000 random poses reproduces its pose."""
    q = np.random.default_rng(11).uniform(LOWER, UPPER, size=(2000, 6))
    target = forward_kinematics(q)
    cand, valid = ik_candidates(target)
    assert valid.any(axis=1).all()
    got = forward_kinematics(cand)[valid]
    want = np.broadcast_to(target[:, None], (*cand.shape[:2], 4, 4))[valid]
    assert np.max(np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=-1)) < 1e-6
    assert max(_rotation_angle(a[:3, :3].T @ b[:3, :3]) for a, b in zip(got, want, strict=True)) < 1e-6


def test_at_most_eight_geometric_configurations() -> None:
    for q in _regular_samples(50, seed=2):
        sols = inverse_kinematics(forward_kinematics(q))
        wrapped = np.concatenate([sols[:, :5], np.mod(sols[:, 5:], 2 * np.pi)], axis=1)
        geometric = {tuple(row) for row in np.round(wrapped, 6).tolist()}
        assert len(geometric) <= 8
        # j6 aliases: every solution's j6 ∓ 2π is listed too when within [−360°, 360°]
        for s in sols:
            alias = s.copy()
            alias[5] -= np.sign(s[5]) * 2 * np.pi
            assert np.min(np.max(np.abs(sols - alias), axis=1)) < 1e-9


def test_batched_candidates_equal_single_calls() -> None:
    qs = _regular_samples(20, seed=3)
    poses = forward_kinematics(qs)
    cand, valid = ik_candidates(poses)
    assert cand.shape == (20, 16, 6) and valid.shape == (20, 16)
    for i in range(20):
        single, single_valid = ik_candidates(poses[i])
        np.testing.assert_array_equal(single_valid, valid[i])
        np.testing.assert_allclose(single[single_valid], cand[i][valid[i]], atol=1e-14)


def test_ik_nearest_picks_the_reference_branch_batched() -> None:
    rng = np.random.default_rng(4)
    qs = _regular_samples(100, seed=4)
    ref = qs + rng.normal(0.0, 0.01, qs.shape)
    got = ik_nearest(forward_kinematics(qs), ref)
    np.testing.assert_allclose(got, qs, atol=1e-9)
    for i in range(5):
        np.testing.assert_allclose(ik_nearest(forward_kinematics(qs[i]), ref[i]), qs[i], atol=1e-9)


def test_wrist_singularity_keeps_reference_j4() -> None:
    q = np.array([0.3, 0.2, 0.4, 0.0, 0.0, 0.5])  # j5 = 0: only j4 + j6 is determined
    target = forward_kinematics(q)
    ref = np.array([0.3, 0.2, 0.4, 0.7, 0.0, 0.0])
    got = ik_nearest(target, ref)
    assert got[3] == pytest.approx(0.7, abs=1e-12)
    assert got[3] + got[5] == pytest.approx(0.5, abs=1e-9)
    np.testing.assert_allclose(forward_kinematics(got), target, atol=1e-9)


def test_shoulder_singularity_keeps_reference_j1() -> None:
    # wrist centre on the J1 axis: the flange 0.085 m along +x from (0, 0, 0.9), tool axis +x
    target = np.eye(4)
    target[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
    target[:3, 3] = [RV6SL[5].d, 0.0, 0.9]
    got = ik_nearest(target, np.array([0.4, 0, 0, 0, 0, 0]))
    assert got[0] == pytest.approx(0.4, abs=1e-12)
    np.testing.assert_allclose(forward_kinematics(got), target, atol=1e-9)


def test_out_of_reach_pose_says_so() -> None:
    target = np.eye(4)
    target[:3, 3] = [2.0, 0.0, 0.5]
    with pytest.raises(UnreachableError, match=r"^flange at \[2.  0.  0.5\] m is out of reach: its wrist centre "
                       r"\[2.    0.    0.415\] m is 1.9161 m from the shoulder, the arm reaches 0.0566 … 0.8166 m"):
        inverse_kinematics(target)
    assert issubclass(UnreachableError, ValueError)


def test_pose_blocked_by_limits_says_which_joints() -> None:
    target = np.eye(4)
    target[:3, 3] = [0.0, 0.0, 0.3]  # inside the arm's reach, but folding back onto the base column
    with pytest.raises(UnreachableError) as info:
        inverse_kinematics(target)
    msg = str(info.value)
    assert msg.startswith("flange at [0.  0.  0.3] m is within reach but all 8 arm/wrist configurations "
                          "violate joint limits (j3=172.1° not in [-129°, 166°]")
    assert msg.endswith("change the target orientation or position")
    with pytest.raises(UnreachableError):
        ik_nearest(np.stack([forward_kinematics(np.zeros(6)), target]), np.zeros(6))


def test_jacobian_matches_finite_differences() -> None:
    tool = np.array([0.0, 0.02, 0.12])
    h = 1e-6
    for q in _regular_samples(10, seed=5):
        jac = geometric_jacobian(q, tool)
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = h
            tp, tm = forward_kinematics(q + dq), forward_kinematics(q - dq)
            v = (tp[:3, :3] @ tool + tp[:3, 3] - tm[:3, :3] @ tool - tm[:3, 3]) / (2 * h)
            dr = (tp[:3, :3] - tm[:3, :3]) / (2 * h) @ forward_kinematics(q)[:3, :3].T  # = skew(ω)
            w = np.array([dr[2, 1], dr[0, 2], dr[1, 0]])
            np.testing.assert_allclose(jac[:3, i], v, atol=1e-8)
            np.testing.assert_allclose(jac[3:, i], w, atol=1e-8)
    batch = _regular_samples(4, seed=6)
    np.testing.assert_allclose(geometric_jacobian(batch), np.stack([geometric_jacobian(q) for q in batch]))
