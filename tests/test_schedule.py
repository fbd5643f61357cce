"""The hand-over timeline rule (timing/schedule.py) and the delivery policies, without physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jahir_sim.result import summarize
from jahir_sim.timing.kalman import KalmanParams, run_filter
from jahir_sim.timing.policies import POLICY_NAMES, make_policy
from jahir_sim.timing.robust import RobustParams
from jahir_sim.timing.schedule import CellTiming, StepSums, simulate_steps, simulate_sums

TIMING = CellTiming(deliver=1.5, fetch=4.0, control_dt=0.01, first_ready=0.0)
PARAMS = KalmanParams(x0=np.array([4.0, 2.0]), Q=np.diag([1.0, 0.2]), r=2.0)


def _ceil_tick(t: float, dt: float) -> float:
    return math.ceil(t / dt - 1e-9) * dt


def _reference_episode(bolts: list[float], durations: list[float], planned: list[float]) -> list[dict[str, float]]:
    """The timeline written out step by step with plain floats: an independent implementation."""
    dt, deliver, fetch = TIMING.control_dt, TIMING.deliver, TIMING.fetch
    t_pick = _ceil_tick(TIMING.first_ready + deliver, dt)
    rows = []
    for d, p in zip(durations, planned, strict=True):
        t_finish = _ceil_tick(t_pick + d, dt)
        ready = _ceil_tick(t_pick + fetch, dt)
        sched = _ceil_tick(t_pick + p - deliver, dt) if math.isfinite(p) else math.inf
        start = max(min(sched, t_finish), ready)
        arrive = start + deliver
        rows.append({"t_pick": t_pick, "t_finish": t_finish, "start": start, "arrive": arrive,
                     "wait": max(0.0, arrive - t_finish), "hold": max(0.0, t_finish - arrive)})
        t_pick = max(arrive, t_finish)
    return rows


def test_fixed_policy_matches_step_by_step_reference() -> None:
    rng = np.random.default_rng(3)
    bolts = rng.integers(1, 6, size=30).astype(float)
    durations = rng.uniform(3.0, 20.0, size=30)
    ev = simulate_steps(bolts, durations, make_policy("fixed", PARAMS, 1, fixed_duration=9.0), TIMING)
    ref = _reference_episode(list(bolts), list(durations), [9.0] * 30)
    np.testing.assert_allclose(ev.t_pick[0], [r["t_pick"] for r in ref], atol=1e-9)
    np.testing.assert_allclose(ev.t_robot_start[0], [r["start"] for r in ref], atol=1e-9)
    np.testing.assert_allclose(ev.human_wait[0], [r["wait"] for r in ref], atol=1e-9)
    np.testing.assert_allclose(ev.robot_hold[0], [r["hold"] for r in ref], atol=1e-9)


def test_early_finisher_gets_delivery_at_barrier_and_waits_one_motion() -> None:
    # Planned 20 s, the human takes 6 s: the barrier fires first and the robot starts at that tick.
    ev = simulate_steps([[3.0]], [[6.0]], make_policy("fixed", PARAMS, 1, fixed_duration=20.0), TIMING)
    assert ev.barrier_triggered[0, 0]
    assert ev.t_robot_start[0, 0] == pytest.approx(ev.t_finish[0, 0])
    assert ev.human_wait[0, 0] == pytest.approx(TIMING.deliver)
    assert ev.robot_hold[0, 0] == 0.0


def test_reactive_always_waits_exactly_the_delivery_time() -> None:
    rng = np.random.default_rng(4)
    d = rng.uniform(5.0, 20.0, size=(8, 30))
    ev = simulate_steps(np.full((8, 30), 3.0), d, make_policy("reactive", PARAMS, 8), TIMING)
    np.testing.assert_allclose(ev.human_wait, TIMING.deliver, atol=1e-9)
    assert ev.barrier_triggered.all()
    assert np.isnan(ev.predicted).all()


def test_oracle_has_zero_wait_and_hold_when_the_robot_is_ready_in_time() -> None:
    rng = np.random.default_rng(5)
    d = rng.uniform(6.0, 20.0, size=(16, 30))  # all longer than fetch + deliver
    ev = simulate_steps(np.full((16, 30), 2.0), d, make_policy("oracle", PARAMS, 16, durations=d), TIMING)
    assert np.max(ev.human_wait) <= TIMING.control_dt + 1e-9
    assert np.max(ev.robot_hold) <= TIMING.control_dt + 1e-9


def test_robot_not_ready_starts_late() -> None:
    # The human is faster than the robot's fetch: the delivery cannot start before t_pick + fetch.
    ev = simulate_steps([[1.0]], [[1.0]], make_policy("oracle", PARAMS, 1, durations=[[1.0]]), TIMING)
    assert ev.t_robot_start[0, 0] == pytest.approx(ev.t_pick[0, 0] + TIMING.fetch)
    assert ev.late[0, 0] > 0


def test_kalman_policy_predictions_equal_the_filter_on_measured_durations() -> None:
    rng = np.random.default_rng(6)
    bolts = rng.integers(1, 6, size=(5, 30)).astype(float)
    d = 4.0 + 2.0 * bolts + rng.normal(0, 1.0, size=bolts.shape)
    ev = simulate_steps(bolts, d, make_policy("kalman", PARAMS, 5), TIMING)
    ref = run_filter(PARAMS, bolts, ev.measured_duration)
    np.testing.assert_allclose(ev.predicted, ref.predicted, atol=1e-12)
    np.testing.assert_allclose(ev.sigma_total, ref.sigma_total, atol=1e-12)
    # Measured durations are the sampled ones seen on the tick grid.
    assert np.max(np.abs(ev.measured_duration - d)) <= TIMING.control_dt + 1e-9


def test_pooled_policy_never_adapts() -> None:
    bolts = np.array([[1.0, 3.0, 1.0]])
    ev = simulate_steps(bolts, np.array([[30.0, 30.0, 30.0]]), make_policy("pooled", PARAMS, 1), TIMING)
    np.testing.assert_allclose(ev.predicted[0], [6.0, 10.0, 6.0])


def test_batched_episodes_equal_single_episodes() -> None:
    rng = np.random.default_rng(7)
    bolts = rng.integers(1, 6, size=(4, 30)).astype(float)
    d = rng.uniform(2.0, 25.0, size=(4, 30))
    robust = RobustParams(PARAMS, 0.02, 50.0, 0.03)
    for name in POLICY_NAMES:
        batch = simulate_steps(bolts, d, make_policy(name, PARAMS, 4, robust_params=robust, durations=d), TIMING)
        for i in range(4):
            single = simulate_steps(bolts[i:i + 1], d[i:i + 1], make_policy(name, PARAMS, 1, robust_params=robust,
                                                                          durations=d[i:i + 1]), TIMING)
            np.testing.assert_array_equal(batch.t_pick[i], single.t_pick[0])
            np.testing.assert_array_equal(batch.human_wait[i], single.human_wait[0])


def test_the_sweep_path_sums_equal_the_recorded_events() -> None:
    """simulate_sums (what a sweep's batch keeps) gives the summaries of simulate_steps' events, value
    for value, and they agree with plain numpy statistics of those events; a single episode alone
    gets exactly its numbers in the batch."""
    rng = np.random.default_rng(3)
    bolts = rng.integers(1, 6, size=(6, 30)).astype(float)
    d = rng.uniform(2.0, 25.0, size=(6, 30))
    robust = RobustParams(PARAMS, 0.02, 50.0, 0.03)
    for name in POLICY_NAMES:
        events = simulate_steps(bolts, d, make_policy(name, PARAMS, 6, robust_params=robust, durations=d), TIMING)
        sums = simulate_sums(bolts, d, make_policy(name, PARAMS, 6, robust_params=robust, durations=d), TIMING, 2)
        from_sums, from_events = summarize(sums), summarize(events)
        for key, value in from_events.items():
            np.testing.assert_array_equal(from_sums[key], value, err_msg=f"{name} {key}")
        # wait and hold over the steps with a delivery after them: all but the last
        np.testing.assert_allclose(from_events["human_wait_mean"], events.human_wait[:, :-1].mean(axis=1), rtol=1e-12)
        np.testing.assert_allclose(from_events["robot_hold_total"], events.robot_hold[:, :-1].sum(axis=1), rtol=1e-12)
        np.testing.assert_array_equal(from_events["barrier_deliveries"], events.barrier_triggered.sum(axis=1))
        np.testing.assert_array_equal(from_events["makespan"], events.t_finish[:, -1])
        err = events.predicted - events.measured_duration
        if name == "reactive":  # no prediction: no RMS
            assert np.all(np.isnan(from_events["rms_all"]))
        else:
            np.testing.assert_allclose(from_events["rms_all"], np.sqrt(np.mean(err**2, axis=1)), rtol=1e-12)
            np.testing.assert_allclose(from_events["rms_after_adaptation"], np.sqrt(np.mean(err[:, 2:] ** 2, axis=1)),
                                       rtol=1e-12)
        one = summarize(simulate_sums(bolts[4:5], d[4:5], make_policy(name, PARAMS, 1, robust_params=robust,
                                                                             durations=d[4:5]), TIMING, 2))
        for key, value in one.items():
            np.testing.assert_array_equal(value, from_sums[key][4:5], err_msg=f"{name} {key} alone")
    with pytest.raises(ValueError, match="adaptation_steps=2, not 3"):
        summarize(StepSums(1, 2), adaptation_steps=3)


def test_bad_timing_is_refused_with_the_field_name() -> None:
    with pytest.raises(ValueError, match=r"CellTiming.deliver must be a finite number > 0 s \(got -1"):
        CellTiming(deliver=-1.0, fetch=1.0, control_dt=0.01)
    with pytest.raises(ValueError, match="unknown policy 'psychic'; choose one of kalman, pooled"):
        make_policy("psychic", PARAMS, 1)


def test_take_delays_the_pick_after_the_barrier_only_when_the_cube_is_already_there() -> None:
    """next t_pick = max(t_arrive, t_finish + take): an independent loop over one episode."""
    from jahir_sim.timing.policies import FixedPolicy

    timing = CellTiming(deliver=1.5, fetch=3.0, control_dt=0.01, first_ready=2.0, take=0.2)
    durations = np.array([[4.0, 9.0, 5.0, 12.0]])
    bolts = np.ones_like(durations)
    ev = simulate_steps(bolts, durations, FixedPolicy(6.0, 1), timing)
    t_pick = 3.5
    for k in range(4):
        assert ev.t_pick[0, k] == pytest.approx(t_pick, abs=1e-9)
        t_finish = math.ceil((t_pick + durations[0, k]) / 0.01 - 1e-9) * 0.01
        scheduled = math.ceil((t_pick + 6.0 - 1.5) / 0.01 - 1e-9) * 0.01
        start = max(min(scheduled, t_finish), t_pick + 3.0)
        assert ev.t_robot_start[0, k] == pytest.approx(start, abs=1e-9)
        t_pick = max(start + 1.5, t_finish + 0.2)


def test_the_oracle_is_given_the_durations_when_built_and_no_policy_is_given_them_later() -> None:
    """forecast(bolts) alone: the oracle's step k is column k of the durations it was built with (k =
    the steps observed so far); without them it cannot be built; past the last step it says so."""
    import inspect

    from jahir_sim.timing.policies import OraclePolicy, Policy

    d = np.array([[5.0, 7.5, 9.0], [6.0, 4.0, 8.0]])
    oracle = OraclePolicy(d)
    for k in range(3):
        np.testing.assert_array_equal(oracle.forecast(np.ones(2)).planned, d[:, k])
        np.testing.assert_array_equal(oracle.forecast(np.ones(2)).planned, d[:, k])  # pure until observed
        oracle.observe(np.ones(2), d[:, k])
    with pytest.raises(ValueError, match="asked for step 4 of 3"):
        oracle.forecast(np.ones(2))
    with pytest.raises(ValueError, match="policy oracle needs the steps' durations"):
        make_policy("oracle", PARAMS, 2)
    with pytest.raises(ValueError, match="durations has 2 rows for a batch of 3"):
        make_policy("oracle", PARAMS, 3, durations=d)
    assert list(inspect.signature(Policy.forecast).parameters) == ["self", "bolts"]
    for name in POLICY_NAMES:
        policy = make_policy(name, PARAMS, 2, robust_params=RobustParams(PARAMS, 0.02, 50.0, 0.03), durations=d)
        assert list(inspect.signature(policy.forecast).parameters) == ["bolts"], name
