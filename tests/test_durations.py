"""The synthetic duration generator: determinism, loop = batch, statistical facts, forced events."""

from __future__ import annotations

import numpy as np
import pytest

from jahir_sim.errors import InputError
from jahir_sim.human.durations import (
    UNIFORMS_PER_STEP,
    UNIFORMS_PER_SUBJECT,
    Cohort,
    Population,
    available_presets,
    load_preset,
    sample_cohort,
    sample_tower,
)

RICH = Population(
    learning_amplitude=5.0,
    learning_decay=2.0,
    disturbance_rate=0.1,
    strategy_change_rate=0.05,
    noise_sd_spread=0.3,
    correlation=0.4,
)
FIELDS = list(Cohort.__dataclass_fields__)


def _loop(pop: Population, n_subjects: int, n_trials: int, n_steps: int, rng: np.random.Generator,
          **forced: object) -> dict[str, np.ndarray]:
    """The step-by-step path the physics sim uses: subject, then per tower its bolts and its steps."""
    out = {k: np.empty((n_subjects, n_trials * n_steps)) for k in ("bolts", "duration", "base", "phase", "dist")}
    for s in range(n_subjects):
        subject = pop.sample_subject(rng, **forced)  # type: ignore[arg-type]
        k = 0
        for _ in range(n_trials):
            for u in sample_tower(rng, n_steps, pop.bolt_min, pop.bolt_max):
                step = subject.next_duration(float(u), rng)
                assert step.step == k + 1 == subject.step
                out["bolts"][s, k], out["duration"][s, k], out["base"][s, k] = u, step.duration, step.base
                out["phase"][s, k], out["dist"][s, k] = step.strategy_phase, step.disturbance
                k += 1
    return out


def test_same_seed_same_arrays_different_seed_different() -> None:
    a = sample_cohort(RICH, 23, 6, 5, np.random.default_rng(7))
    b = sample_cohort(RICH, 23, 6, 5, np.random.default_rng(7))
    c = sample_cohort(RICH, 23, 6, 5, np.random.default_rng(8))
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.duration, c.duration)
    assert not np.array_equal(a.bolts, c.bolts)


def test_vectorised_cohort_equals_step_by_step_loop_value_for_value() -> None:
    forced = {"forced_disturbances": {21: 15.0, 3: 2.5}, "forced_strategy_change": (10, 3.0, -0.5)}
    batch = sample_cohort(RICH, 60, 6, 5, np.random.default_rng(3), **forced)  # type: ignore[arg-type]
    loop = _loop(RICH, 60, 6, 5, np.random.default_rng(3), **forced)
    np.testing.assert_array_equal(batch.bolts.reshape(60, -1), loop["bolts"])
    np.testing.assert_array_equal(batch.duration.reshape(60, -1), loop["duration"])
    np.testing.assert_array_equal(batch.base.reshape(60, -1), loop["base"])
    np.testing.assert_array_equal(batch.strategy_phase.reshape(60, -1), loop["phase"])
    np.testing.assert_array_equal(batch.disturbance.reshape(60, -1), loop["dist"])
    # Random strategy changes before step 10 happened for some subjects and pre-empted the forced one.
    first_change = np.argmax(loop["phase"], axis=1) + 1
    assert np.any(first_change < 10) and np.any(first_change == 10)


@pytest.mark.parametrize("pop", [
    Population(bolt_min=2, bolt_max=3, disturbance_rate=0.3),  # 2 levels: constant towers (moved) are common
    Population(disturbance_rate=0.0, strategy_change_rate=0.0, learning_amplitude=3.0),  # rates 0: u2..u5 unread
])
def test_vectorised_cohort_equals_the_loop_for_moved_towers_and_zero_rates(pop: Population) -> None:
    batch = sample_cohort(pop, 80, 6, 5, np.random.default_rng(4))
    loop = _loop(pop, 80, 6, 5, np.random.default_rng(4))
    for name, key in (("bolts", "bolts"), ("duration", "duration"), ("base", "base"), ("disturbance", "dist")):
        np.testing.assert_array_equal(getattr(batch, name).reshape(80, -1), loop[key])


def test_fixed_number_of_uniforms_per_subject_tower_and_step() -> None:
    rng, ref = np.random.default_rng(1), np.random.default_rng(1)
    subject = RICH.sample_subject(rng)
    ref.random(UNIFORMS_PER_SUBJECT)
    sample_tower(rng, 5)
    ref.random(6)
    subject.next_duration(3, rng)
    ref.random(UNIFORMS_PER_STEP)
    assert rng.random() == ref.random()


def test_big_cohort_matches_population_parameters() -> None:
    pop = Population(offset_mean=6.0, slope_mean=2.0, offset_sd=1.5, slope_sd=0.5, correlation=-0.6,
                     noise_sd=1.2, learning_amplitude=0.0, disturbance_rate=0.0)
    n = 20000
    c = sample_cohort(pop, n, 6, 5, np.random.default_rng(11))
    # Subject parameters: means within 4 standard errors, spreads and correlation within 3 %.
    assert abs(c.offset.mean() - 6.0) < 4 * 1.5 / np.sqrt(n)
    assert abs(c.slope.mean() - 2.0) < 4 * 0.5 / np.sqrt(n)
    assert c.offset.std() == pytest.approx(1.5, rel=0.03)
    assert c.slope.std() == pytest.approx(0.5, rel=0.03)
    assert np.corrcoef(c.offset, c.slope)[0, 1] == pytest.approx(-0.6, abs=0.02)
    # Durations: pooled line (np.polyfit, independent of our OLS) has the population's mean line;
    # each subject's residual about its own true line has sd noise_sd.
    u = c.bolts.reshape(-1).astype(float)
    z = c.duration.reshape(-1)
    slope, offset = np.polyfit(u, z, 1)
    assert slope == pytest.approx(2.0, abs=0.02)
    assert offset == pytest.approx(6.0, abs=0.05)
    resid = c.duration - (c.offset[:, None, None] + c.slope[:, None, None] * c.bolts)
    assert resid.std() == pytest.approx(1.2, rel=0.01)
    assert abs(resid.mean()) < 0.01
    # Bolt counts: 1..5, all used about equally, every tower with ≥ 2 distinct counts.
    assert set(np.unique(c.bolts)) == {1, 2, 3, 4, 5}
    np.testing.assert_allclose(np.bincount(c.bolts.reshape(-1))[1:] / c.bolts.size, 0.2, atol=0.005)
    assert np.all(np.ptp(c.bolts, axis=-1) > 0)


def test_learning_and_disturbance_components_have_their_distributions() -> None:
    pop = Population(learning_amplitude=6.0, learning_spread=0.5, learning_decay=3.0,
                     disturbance_rate=0.05, disturbance_median=8.0, disturbance_sigma=0.7)
    c = sample_cohort(pop, 20000, 6, 5, np.random.default_rng(5))
    learning = c.learning.reshape(20000, -1)
    assert learning[:, 0].mean() == pytest.approx(6.0, rel=0.02)  # lognormal with its mean kept
    np.testing.assert_allclose(learning[:, 3] / learning[:, 0], np.exp(-3.0 / 3.0), rtol=1e-12)
    d = c.disturbance.reshape(-1)
    hit = d > 0
    assert hit.mean() == pytest.approx(0.05, abs=0.002)
    assert np.median(d[hit]) == pytest.approx(8.0, rel=0.03)
    assert np.std(np.log(d[hit])) == pytest.approx(0.7, rel=0.03)


def test_forced_disturbance_at_step_21_lengthens_exactly_that_step() -> None:
    pop = Population(learning_amplitude=3.0, disturbance_rate=0.0)
    plain = sample_cohort(pop, 50, 6, 5, np.random.default_rng(2)).duration.reshape(50, -1)
    hit = sample_cohort(pop, 50, 6, 5, np.random.default_rng(2), forced_disturbances={21: 10.0})
    z = hit.duration.reshape(50, -1)
    others = np.arange(30) != 20
    np.testing.assert_array_equal(z[:, others], plain[:, others])
    np.testing.assert_allclose(z[:, 20] - plain[:, 20], 10.0, rtol=0, atol=1e-12)
    assert np.all(hit.disturbance.reshape(50, -1)[:, others] == 0)
    # The same through the one-subject interface.
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    a, b = pop.sample_subject(rng_a), pop.sample_subject(rng_b, forced_disturbances={21: 10.0})
    za = [a.next_duration(3, rng_a).duration for _ in range(30)]
    zb = [b.next_duration(3, rng_b).duration for _ in range(30)]
    diff = np.array(zb) - np.array(za)
    assert np.flatnonzero(diff).tolist() == [20]
    assert diff[20] == pytest.approx(10.0, abs=1e-12)


def test_forced_strategy_change_shifts_the_line_from_that_step_on() -> None:
    pop = Population(strategy_change_rate=0.0)
    rng = np.random.default_rng(9)
    subject = pop.sample_subject(rng, forced_strategy_change=(12, 4.0, -1.0))
    a, b = subject.offset, subject.slope
    steps = [subject.next_duration(k % 5 + 1, rng) for k in range(30)]
    for s in steps:
        if s.step < 12:
            assert s.strategy_phase == 0 and s.base == pytest.approx(a + b * s.bolts, abs=1e-12)
        else:
            assert s.strategy_phase == 1 and s.base == pytest.approx(a + 4 + (b - 1) * s.bolts, abs=1e-12)


def test_sample_tower_range_and_distinct_counts() -> None:
    rng = np.random.default_rng(0)
    towers = np.array([sample_tower(rng, 5, 2, 3) for _ in range(2000)])  # 2 levels: constant towers are common
    assert towers.min() == 2 and towers.max() == 3
    assert np.all(np.ptp(towers, axis=1) == 1)
    with pytest.raises(InputError, match=r"bolt_max: must exceed bolt_min \(got 3\.\.3\)"):
        sample_tower(rng, 5, 3, 3)


def test_population_validation_names_the_field() -> None:
    with pytest.raises(InputError, match=r"^population\.noise_sd: Input should be greater than or equal to 0"):
        Population.from_dict({"noise_sd": -1})
    with pytest.raises(InputError, match=r"bolt_max \(2\) must exceed bolt_min \(4\)"):
        Population.from_dict({"bolt_min": 4, "bolt_max": 2})
    with pytest.raises(InputError, match=r"population\.colour: Extra inputs are not permitted"):
        Population.from_dict({"colour": "red"})


def test_next_duration_rejects_bad_bolts_and_counts_steps() -> None:
    rng = np.random.default_rng(0)
    subject = Population().sample_subject(rng)
    with pytest.raises(InputError, match=r"bolts: must be a finite number ≥ 0 \(got -1\)"):
        subject.next_duration(-1, rng)
    assert subject.step == 0
    assert subject.next_duration(2, rng).step == 1 and subject.step == 1


def test_paper_preset_loads_and_unknown_preset_lists_choices() -> None:
    assert "paper" in available_presets()
    preset = load_preset("paper")
    assert (preset.n_subjects, preset.n_trials, preset.n_steps) == (23, 6, 5)
    assert preset.population.bolt_min == 1 and preset.population.bolt_max == 5
    with pytest.raises(InputError, match=r"^unknown preset 'nope' \(available: paper; or a \.json path\)$"):
        load_preset("nope")
