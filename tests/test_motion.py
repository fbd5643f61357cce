"""Ruckig and minimum-jerk joint trajectories: limits, timing, end states, the quintic profile."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from ruckig import Ruckig, Trajectory

from jahir_sim.errors import InputError
from jahir_sim.robot.kinematics import (
    LOWER,
    MAX_SPEED,
    UPPER,
    UnreachableError,
    forward_kinematics,
    geometric_jacobian,
    ik_nearest,
)
from jahir_sim.robot.motion import (
    JointLimits,
    JointTrajectory,
    _ruckig_input,
    limit_ratios,
    limits_for_duration,
    minimum_duration,
    minjerk_minimum_duration,
    plan_minjerk,
    plan_motion,
    plan_ruckig,
    quintic,
    ruckig_minimum_duration,
)

LIMITS = JointLimits.default()
DT = 1e-3

# A plausible delivery: tool axis horizontal towards the human (+x), ready pose back and up.
_R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _pose(p: list[float], r: np.ndarray = _R) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = p
    return t


READY = _pose([0.45, -0.1, 0.55])
HANDOVER = _pose([0.65, 0.2, 0.35])
Q_HOME = np.array([0.0, 0.0, np.pi / 2, 0.0, np.pi / 2, 0.0])
Q_READY = ik_nearest(READY, Q_HOME)
Q_HANDOVER = ik_nearest(HANDOVER, Q_READY)


def _grid(duration: float) -> np.ndarray:
    """1 ms grid with 20 ms of rest before and after the motion."""
    return np.arange(-0.02, duration + 0.02 + DT / 2, DT)


def _random_pairs(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    lo, hi = LOWER * 0.9, UPPER * 0.9
    return [(rng.uniform(lo, hi), rng.uniform(lo, hi)) for _ in range(n)]


# ---------------------------------------------------------------- limits


def test_default_limits_from_published_speeds() -> None:
    lim = JointLimits.default(speed_factor=0.5, accel_time=0.3, jerk_time=0.1)
    v, a, j = lim.arrays
    np.testing.assert_allclose(v, 0.5 * MAX_SPEED)
    np.testing.assert_allclose(a, v / 0.3)
    np.testing.assert_allclose(j, a / 0.1)
    assert hash(lim) == hash(JointLimits.default())


def test_limit_validation_names_the_field() -> None:
    with pytest.raises(InputError, match=r"^limits\.jerk\[2\]: must be a finite number > 0 \(got -1\.0\)$"):
        JointLimits((1.0,) * 6, (1.0,) * 6, (1.0, 1.0, -1.0, 1.0, 1.0, 1.0))
    with pytest.raises(InputError, match=r"^limits\.velocity: must be 6 numbers, one per joint \(got shape \(5,\)\)$"):
        JointLimits((1.0,) * 5, (1.0,) * 6, (1.0,) * 6)
    with pytest.raises(InputError, match=r"^limits\.speed_factor: must be in \(0, 1\] \(got 1\.5\)"):
        JointLimits.default(speed_factor=1.5)


def test_limit_ratios_of_a_sine_equal_the_analytic_maxima() -> None:
    amp = np.array([0.5, 0.2, 1.0, 0.1, 0.3, 0.05])
    omega = 2 * np.pi * np.array([1.0, 2.0, 0.5, 3.0, 1.0, 4.0])
    dt = 1e-4
    t = np.arange(0.0, 2.0, dt)
    q = amp * np.sin(omega * t[:, None])
    lim = JointLimits(tuple(np.full(6, 2.0)), tuple(np.full(6, 20.0)), tuple(np.full(6, 400.0)))
    vr, ar, jr = limit_ratios(q, dt, lim)
    assert vr == pytest.approx(np.max(amp * omega) / 2.0, rel=1e-5)
    assert ar == pytest.approx(np.max(amp * omega**2) / 20.0, rel=1e-5)
    assert jr == pytest.approx(np.max(amp * omega**3) / 400.0, rel=1e-5)
    with pytest.raises(ValueError, match=r"q_samples must have shape \(N ≥ 4, 6\)"):
        limit_ratios(q[:3], dt, lim)


def test_time_scaling_makes_a_delivery_take_the_requested_time() -> None:
    t_min = ruckig_minimum_duration(Q_READY, Q_HANDOVER, LIMITS)
    slow = limits_for_duration(LIMITS, t_min, 1.5)
    assert plan_ruckig(Q_READY, Q_HANDOVER, slow).duration == pytest.approx(1.5, abs=1e-9)
    tm = minjerk_minimum_duration(READY, HANDOVER, LIMITS, Q_READY)
    slow_mj = limits_for_duration(LIMITS, tm, 1.5)
    assert minjerk_minimum_duration(READY, HANDOVER, slow_mj, Q_READY) == pytest.approx(1.5, rel=1e-9)
    with pytest.raises(ValueError, match="needs velocity limits above the RV-6SL's published speed"):
        limits_for_duration(LIMITS, t_min, t_min / 3.0)


# ---------------------------------------------------------------- ruckig


def test_ruckig_sampler_equals_ruckig_at_time() -> None:
    traj = plan_ruckig(Q_READY, Q_HANDOVER, LIMITS, 1.5)
    raw = Trajectory(6)
    Ruckig(6).calculate(_ruckig_input(traj.q0, traj.q1, LIMITS, 1.5), raw)
    ts = np.random.default_rng(0).uniform(0.0, traj.duration, 300)
    q, qd, qdd = traj.sample(ts)
    ref = np.array([np.array(raw.at_time(float(t))) for t in ts])  # (300, 3, 6)
    np.testing.assert_allclose(q, ref[:, 0], atol=1e-12)
    np.testing.assert_allclose(qd, ref[:, 1], atol=1e-12)
    np.testing.assert_allclose(qdd, ref[:, 2], atol=1e-10)


@pytest.mark.parametrize("seed", [0, 1])
def test_ruckig_respects_limits_and_ends_at_rest(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for q0, q1 in _random_pairs(6, seed):
        requested = float(rng.uniform(0.2, 4.0))
        traj = plan_ruckig(q0, q1, LIMITS, requested)
        assert isinstance(traj, JointTrajectory)
        # the profile itself: jerk, acceleration at the knots (a is piecewise linear), velocity densely
        assert np.all(np.abs(traj.j) <= np.array(LIMITS.jerk)[:, None] * (1 + 1e-9))
        assert np.all(np.abs(traj.a) <= np.array(LIMITS.acceleration)[:, None] * (1 + 1e-9))
        _, qd, _ = traj.sample(np.linspace(0.0, traj.duration, 5001))
        assert np.all(np.abs(qd) <= np.array(LIMITS.velocity) * (1 + 1e-9))
        # the sampled trajectory, by finite differences, as the episode reports it
        q, _, _ = traj.sample(_grid(traj.duration))
        assert max(limit_ratios(q, DT, LIMITS)) <= 1 + 1e-6
        assert np.all(q >= LOWER - 1e-12) and np.all(q <= UPPER + 1e-12)
        # rest to rest, all joints synchronised
        for t, target in ((0.0, q0), (traj.duration, q1)):
            qe, qde, qdde = traj.sample(t)
            np.testing.assert_allclose(qe, target, atol=1e-9)
            np.testing.assert_allclose(qde, 0.0, atol=1e-9)
            np.testing.assert_allclose(qdde, 0.0, atol=1e-7)
        moving = np.abs(q1 - q0) > 1e-9
        np.testing.assert_allclose(traj.knots[moving, 7], traj.duration, atol=1e-9)
        # arrival time: as requested when feasible, else the fastest, with the lateness reported
        fastest = ruckig_minimum_duration(q0, q1, LIMITS)
        if requested >= fastest:
            assert traj.duration == pytest.approx(requested, abs=1e-9)
            assert traj.lateness == 0.0
        else:
            assert traj.duration == pytest.approx(fastest, abs=1e-9)
            assert traj.lateness == pytest.approx(fastest - requested, abs=1e-9)


def test_ruckig_lateness_when_the_request_is_too_short() -> None:
    fastest = ruckig_minimum_duration(Q_READY, Q_HANDOVER, LIMITS)
    traj = plan_ruckig(Q_READY, Q_HANDOVER, LIMITS, fastest / 2)
    assert traj.requested_duration == fastest / 2
    assert traj.duration == pytest.approx(fastest, abs=1e-9)
    assert traj.lateness == pytest.approx(fastest / 2, abs=1e-9)
    # time-optimal: some joint is at its velocity, acceleration or jerk limit
    q, _, _ = traj.sample(np.arange(0.0, traj.duration, 1e-4))
    assert max(limit_ratios(q, 1e-4, LIMITS)) > 0.99


def test_ruckig_rejects_joints_outside_limits() -> None:
    q = Q_READY.copy()
    q[1] = np.deg2rad(140.0)
    with pytest.raises(ValueError, match=r"^q1: j2 = 140\.00° is outside its limits \[-92°, 135°\]$"):
        plan_ruckig(Q_READY, q, LIMITS)


def test_trajectories_pickle() -> None:
    for traj in (plan_ruckig(Q_READY, Q_HANDOVER, LIMITS, 1.5), plan_minjerk(READY, HANDOVER, 1.5, Q_READY)):
        back = pickle.loads(pickle.dumps(traj))
        ts = np.linspace(0.0, 1.5, 7)
        np.testing.assert_array_equal(back.sample(ts)[0], traj.sample(ts)[0])


# ---------------------------------------------------------------- minimum jerk


def test_quintic_profile_facts() -> None:
    s, ds, dds, _ = quintic(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ds, [0.0, 1.875, 0.0])
    np.testing.assert_allclose(dds, [0.0, 0.0, 0.0], atol=1e-12)


def test_minjerk_tool_follows_the_quintic_exactly() -> None:
    duration = 1.5
    traj = plan_minjerk(READY, HANDOVER, duration, Q_READY)
    assert isinstance(traj, JointTrajectory)
    ts = np.r_[0.0, np.sort(np.random.default_rng(8).uniform(0.0, duration, 299)), duration]
    q, qd, qdd = traj.sample(ts)
    fk = forward_kinematics(q)
    s = quintic(ts / duration)[0]
    dx = HANDOVER[:3, 3] - READY[:3, 3]
    np.testing.assert_allclose(fk[:, :3, 3], READY[:3, 3] + s[:, None] * dx, atol=1e-6)
    # orientation: READY and HANDOVER share it, so it stays constant
    np.testing.assert_allclose(fk[:, :3, :3], np.broadcast_to(_R, (301, 3, 3)), atol=1e-6)
    # ends: at the IK solutions, at rest
    np.testing.assert_allclose(q[0], Q_READY, atol=1e-9)
    np.testing.assert_allclose(q[-1], Q_HANDOVER, atol=1e-9)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-9)
    np.testing.assert_allclose(qdd[[0, -1]], 0.0, atol=1e-6)
    # peak tool speed at τ = 0.5 is 1.875 |Δx| / T (finite difference of FK around the midpoint)
    h = 1e-6
    mid = forward_kinematics(traj.sample(np.array([duration / 2 - h, duration / 2 + h]))[0])[:, :3, 3]
    speed = np.linalg.norm(mid[1] - mid[0]) / (2 * h)
    assert speed == pytest.approx(1.875 * np.linalg.norm(dx) / duration, rel=1e-6)


def test_minjerk_interpolated_sample_equals_exact_ik() -> None:
    traj = plan_minjerk(READY, HANDOVER, 1.5, Q_READY)
    ts = np.random.default_rng(7).uniform(-0.1, 1.6, 500)
    q, qd, qdd = traj.sample(ts)
    qe, qde, qdde, _ = traj.exact_sample(ts)
    np.testing.assert_allclose(q, qe, atol=1e-10)
    np.testing.assert_allclose(qd, qde, atol=1e-8)
    np.testing.assert_allclose(qdd, qdde, atol=1e-6)


def test_minjerk_joint_rates_match_finite_differences() -> None:
    traj = plan_minjerk(READY, HANDOVER, 1.5, Q_READY)
    ts = np.linspace(0.1, 1.4, 27)
    h = 1e-5
    _, qd, qdd, qddd = traj.exact_sample(ts)
    qp, qdp, qddp, _ = traj.exact_sample(ts + h)
    qm, qdm, qddm, _ = traj.exact_sample(ts - h)
    np.testing.assert_allclose(qd, (qp - qm) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(qdd, (qdp - qdm) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(qddd, (qddp - qddm) / (2 * h), atol=1e-4)
    # at the start (at rest) the joint jerk is J⁻¹ times the tool's jerk 60 Δx / T³
    _, _, _, j0 = traj.exact_sample(0.0)
    dx = HANDOVER[:3, 3] - READY[:3, 3]
    np.testing.assert_allclose(geometric_jacobian(Q_READY) @ j0, np.r_[60 * dx / 1.5**3, 0, 0, 0], atol=1e-9)


def test_minjerk_rotation_is_a_quintic_timed_rotation_about_a_fixed_axis() -> None:
    angle = np.deg2rad(60.0)
    c, s_ = np.cos(angle), np.sin(angle)
    rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    end = _pose([0.6, 0.25, 0.4], rz @ _R)
    traj = plan_minjerk(READY, end, 1.2, Q_READY)
    ts = np.linspace(0.0, 1.2, 61)
    fk = forward_kinematics(traj.sample(ts)[0])
    for t, pose in zip(ts, fk, strict=True):
        a = quintic(t / 1.2)[0] * angle
        ca, sa = np.cos(a), np.sin(a)
        expected = np.array([[ca, -sa, 0.0], [sa, ca, 0.0], [0.0, 0.0, 1.0]]) @ _R
        np.testing.assert_allclose(pose[:3, :3], expected, atol=1e-6)


def test_minjerk_with_a_tool_offset_moves_the_tool_point_on_the_quintic() -> None:
    tool = np.eye(4)
    tool[:3, 3] = [0.0, 0.01, 0.12]  # grasp point 12 cm beyond the flange
    start, end = READY @ tool, HANDOVER @ tool
    traj = plan_minjerk(start, end, 1.5, Q_READY, tool=tool)
    ts = np.linspace(0.0, 1.5, 101)
    q, qd, _ = traj.sample(ts)
    tcp = forward_kinematics(q) @ tool
    s = quintic(ts / 1.5)[0]
    np.testing.assert_allclose(tcp[:, :3, 3], start[:3, 3] + s[:, None] * (end[:3, 3] - start[:3, 3]), atol=1e-6)
    # and the tool-point Jacobian maps qd to the quintic's velocity
    v = (geometric_jacobian(q, tool[:3, 3]) @ qd[..., None])[..., :3, 0]
    ds = quintic(ts / 1.5)[1] / 1.5
    np.testing.assert_allclose(v, ds[:, None] * (end[:3, 3] - start[:3, 3]), atol=1e-8)


def test_minjerk_stretches_to_respect_limits_and_reports_lateness() -> None:
    fastest = minjerk_minimum_duration(READY, HANDOVER, LIMITS, Q_READY)
    late = plan_minjerk(READY, HANDOVER, 0.5, Q_READY, limits=LIMITS)
    assert late.duration == pytest.approx(fastest, rel=1e-12)
    assert late.lateness == pytest.approx(fastest - 0.5, rel=1e-12)
    assert max(limit_ratios(late.sample(_grid(late.duration))[0], DT, LIMITS)) <= 1 + 1e-6
    # and it is tight, not needlessly slow. (The quintic's jerk peaks at the jump from rest at t = 0;
    # a difference stencil of width 3·dt averages it, so the ratio approaches 1 from below as dt → 0.)
    fine = np.arange(-1e-3, late.duration + 1e-3, 1e-4)
    ratios = limit_ratios(late.sample(fine)[0], 1e-4, LIMITS)
    assert 0.995 < max(ratios) <= 1 + 1e-6
    on_time = plan_minjerk(READY, HANDOVER, 1.5, Q_READY, limits=LIMITS)
    assert on_time.duration == 1.5 and on_time.lateness == 0.0


def test_minjerk_path_out_of_reach_raises() -> None:
    far = _pose([1.2, 0.2, 0.35])
    with pytest.raises(UnreachableError, match=r"^minimum-jerk path at τ = 0\.\d{3}: flange at .* is out of reach"):
        plan_minjerk(READY, far, 1.5, Q_READY)


# ---------------------------------------------------------------- one entry point


def test_plan_motion_dispatches_to_both_planners() -> None:
    r = plan_motion("ruckig", READY, HANDOVER, LIMITS, 1.5, Q_READY)
    np.testing.assert_allclose(r.q0, Q_READY, atol=1e-12)
    np.testing.assert_allclose(r.q1, Q_HANDOVER, atol=1e-12)
    assert r.duration == pytest.approx(1.5, abs=1e-9)
    fastest = minimum_duration("ruckig", READY, HANDOVER, LIMITS, Q_READY)
    assert plan_motion("ruckig", READY, HANDOVER, LIMITS, None, Q_READY).duration == pytest.approx(fastest)
    m = plan_motion("minjerk", READY, HANDOVER, LIMITS, None, Q_READY)
    assert m.duration == pytest.approx(minimum_duration("minjerk", READY, HANDOVER, LIMITS, Q_READY))
    with pytest.raises(InputError, match=r"^motion: must be 'ruckig' or 'minjerk' \(got 'linear'\)$"):
        plan_motion("linear", READY, HANDOVER, LIMITS, 1.5, Q_READY)  # type: ignore[arg-type]
