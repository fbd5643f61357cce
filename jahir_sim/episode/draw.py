"""The episode's human: its subject, bolt counts and step durations, drawn ONE way for both modes.

The physics runner and the timing-only mode see the same human for the same (scenario, seed)
because both take it from `draw_episode`. Everything is drawn in advance, before the episode runs,
from the episode's own stream of uniforms, `streams.uniforms(seed, n)` (a counter-based SplitMix64
stream; until issue 16 it was `numpy.random.default_rng(seed).random(n)`), in this order (the order
of `sample_cohort` for one subject):

1. the subject: `subject_population().sample_subject(rng, forced_disturbances, forced_strategy_change)`
   — 4 uniforms. With an explicit `human.subject` the population has no spread, so the draw gives
   exactly that subject (the 4 uniforms are still consumed: the rest of the stream stays the same);
2. for each tower t = 1..towers, in order:
   a. its bolt counts: `sample_tower(rng, joins, bolt_min, bolt_max)` — joins + 1 uniforms, consumed
      even when `task.bolts` gives the counts explicitly (then those replace the drawn ones);
   b. for each join: `subject.next_duration(bolts, rng)` — 6 uniforms per step.

Any other randomness of an episode (e.g. in the physics runner) must come from other streams,
`aux_rng(seed, stream)` with stream ≥ 1, never from this one.

`draw_episodes(scenario, seeds)` is the same for many seeds at once: the same uniforms, drawn as
rows (one uniform of every seed a row, `streams.StreamRows`, array operations over all seeds; only
the rows the population reads), transformed with array operations on those rows
(`cohort_from_columns`) when the bolts are random — equal, value for value, to `draw_episode` per
seed (tested) — and a loop of `draw_episode` otherwise. Its (B, K) arrays are transposes of
step-major (K, B) ones: a step of every episode is a contiguous row, what the scheduler reads.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from jahir_sim.scenario import Scenario
from jahir_sim.streams import BlockStream, StreamRows, uniform_block

__all__ = ["COMPONENTS", "EpisodeDraw", "EpisodeDraws", "aux_rng", "draw_episode", "draw_episodes", "replay_draw"]

FloatArray = NDArray[np.float64]
#: What a duration is made of (seconds per step) and the strategy phase (0/1): stored with the draw.
COMPONENTS: tuple[str, ...] = ("base", "learning", "noise", "disturbance", "strategy_phase")
_SUBJECT_KEYS: tuple[str, ...] = ("offset", "slope", "noise_sd", "learning_amplitude")


@dataclass(frozen=True)
class EpisodeDraw:
    """One episode's human, drawn in advance.

    Attributes:
        bolts: (K,) bolt counts of the K steps (towers one after another).
        durations: (K,) the subject's sampled step durations (s): from the pick until the hand is back.
        subject: the subject's initial offset, slope, noise_sd and learning_amplitude.
        components: `COMPONENTS` → (K,) arrays; durations = max(min_duration, base + learning + noise + disturbance).
    """

    bolts: FloatArray
    durations: FloatArray
    subject: dict[str, float]
    components: dict[str, FloatArray]


@dataclass(frozen=True)
class EpisodeDraws:
    """B episodes' humans: arrays of shape (B, K); `subject` values of shape (B,)."""

    bolts: FloatArray
    durations: FloatArray
    subject: dict[str, FloatArray]
    components: dict[str, FloatArray]

    def episode(self, i: int) -> EpisodeDraw:
        """Episode i as an `EpisodeDraw`."""
        return EpisodeDraw(
            self.bolts[i],
            self.durations[i],
            {k: float(v[i]) for k, v in self.subject.items()},
            {k: v[i] for k, v in self.components.items()},
        )


def aux_rng(seed: int, stream: int) -> np.random.Generator:
    """An independent generator for randomness other than the human's (stream ≥ 1)."""
    if stream < 1:
        raise ValueError("stream 0 is the human's (draw_episode); use stream ≥ 1")
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(stream,)))


def _forced(scenario: Scenario) -> tuple[dict[int, float], tuple[int, float, float] | None]:
    return scenario.disturbance.forced(), scenario.strategy.forced()


def draw_episode(scenario: Scenario, seed: int) -> EpisodeDraw:
    """The human of episode `seed`, step by step with the population API (the reference definition);
    with `human.data`, the measured subject of that seed, replayed (`replay_draw`)."""
    from jahir_sim.human.durations import sample_tower, uniforms_per_subject_block

    if scenario.human.data is not None:
        return replay_draw(scenario, seed)

    rng = BlockStream(uniform_block([seed], uniforms_per_subject_block(scenario.task.towers, scenario.task.joins))[0])
    pop = scenario.subject_population()
    forced_d, forced_s = _forced(scenario)
    subject = pop.sample_subject(rng, forced_disturbances=forced_d, forced_strategy_change=forced_s)
    info = {k: float(getattr(subject, k)) for k in _SUBJECT_KEYS}
    explicit = None if scenario.task.bolts == "random" else scenario.bolt_sequence().astype(np.float64)
    joins = scenario.task.joins
    bolts: list[float] = []
    samples = []
    for t in range(scenario.task.towers):
        tower = sample_tower(rng, joins, pop.bolt_min, pop.bolt_max).astype(np.float64)
        if explicit is not None:
            tower = explicit[t * joins : (t + 1) * joins]
        for u in tower:
            samples.append(subject.next_duration(float(u), rng))
            bolts.append(float(u))
    components = {name: np.array([getattr(s, name) for s in samples], dtype=np.float64) for name in COMPONENTS}
    durations = np.array([s.duration for s in samples], dtype=np.float64)
    return EpisodeDraw(np.array(bolts), durations, info, components)


def draw_episodes(scenario: Scenario, seeds: Sequence[int], details: bool = True) -> EpisodeDraws:
    """The humans of many episodes at once; episode i equals `draw_episode(scenario, seeds[i])`.

    `details=False`: bolts and durations only, `subject` and `components` left empty (what the
    timing mode's sweep path needs; saves their arrays).
    """
    if scenario.task.bolts != "random" or scenario.human.data is not None:
        draws = [draw_episode(scenario, int(s)) for s in seeds]
        return _stack(draws)
    from jahir_sim.human.durations import cohort_from_columns, uniforms_per_subject_block

    # a chunk of seeds at a time, its uniforms cache-sized (issue 16: the whole batch's block, 1.8 kB an
    # episode, went to memory and back between drawing and transforming it; chunked, the draw took
    # ~0.6× the time): every episode's numbers are its own, so the result is the same. The uniforms
    # are drawn as rows, one uniform of every episode of the chunk a row, and only the rows the
    # transform reads (`streams.StreamRows`), so every array operation of the transform runs on
    # contiguous rows, and the results come out step-major (K, B): the arrays returned are their
    # (B, K) transposes, what the scheduler reads a step at a time without a copy
    towers, joins = scenario.task.towers, scenario.task.joins
    n_seq, block = towers * joins, uniforms_per_subject_block(towers, joins)
    rows = max(64, _CHUNK_BYTES // (8 * block))
    pop = scenario.subject_population()
    forced_d, forced_s = _forced(scenario)
    n = len(seeds)
    names = list(COMPONENTS[:-1]) if details else []
    bolts, durations = np.empty((n_seq, n)), np.empty((n_seq, n))
    out = {name: np.empty((n_seq, n)) for name in names}
    phase = np.empty((n_seq, n)) if details else None
    subject = {k: np.empty(n) for k in _SUBJECT_KEYS} if details else {}
    seed_array = seeds if isinstance(seeds, np.ndarray) else _as_array(seeds)  # converted once, sliced
    for lo in range(0, n, rows):
        hi = min(n, lo + rows)
        part = cohort_from_columns(pop, StreamRows(seed_array[lo:hi]), towers, joins, forced_d, forced_s, details)
        bolts[:, lo:hi], durations[:, lo:hi] = part["bolts_float"], part["duration"]
        for name in names:
            out[name][:, lo:hi] = part[name]
        if phase is not None:
            phase[:, lo:hi] = part["strategy_phase"]
        for k, v in subject.items():
            v[lo:hi] = part[k]
    components = {name: out[name].T for name in COMPONENTS[:-1]} if details else {}
    if phase is not None:
        components["strategy_phase"] = phase.T
    return EpisodeDraws(bolts=bolts.T, durations=durations.T, subject=subject,
                        components=components)


def _as_array(seeds: Sequence[int]) -> Any:
    """The seeds as one integer array (numpy's C conversion), or as they are if one does not fit
    (beyond 64 bits: `streams` takes its reference path for those)."""
    try:
        return np.asarray(seeds, dtype=np.uint64)
    except (OverflowError, TypeError, ValueError):
        return seeds


#: bytes of uniforms drawn and transformed at a time (about half a core's L2 cache here)
_CHUNK_BYTES = 3 << 19


def replay_draw(scenario: Scenario, seed: int) -> EpisodeDraw:
    """Episode `seed` with `human.data`: the chosen subject's measured bolts and durations
    (`human.replay`), forced disturbances and a forced strategy change added on top. No random draw.

    `subject`: offset and slope of the subject's least-squares line over the replayed steps,
    noise_sd the sd of its residuals, learning_amplitude NaN (not estimated). `components`: base =
    the measured duration (plus a forced strategy change's jump), learning and noise 0, disturbance
    the forced extra seconds.
    """
    from jahir_sim.human.replay import replay_sequence

    n = scenario.task.n_steps
    _, bolts, measured = replay_sequence(str(scenario.human.data), scenario.human.subject_id, seed, n)
    k = np.arange(1, n + 1)
    disturbance = np.zeros(n)
    for step, extra in scenario.disturbance.forced().items():
        disturbance[k == step] = extra
    phase = np.zeros(n)
    forced = scenario.strategy.forced()
    base = measured.copy()
    if forced is not None:
        on = k >= forced[0]
        phase[on] = 1.0
        base[on] += forced[1] + forced[2] * bolts[on]
    durations = np.maximum(base + disturbance, 0.0)
    design = np.column_stack([np.ones(n), bolts])
    coef, *_ = np.linalg.lstsq(design, measured, rcond=None)
    resid = measured - design @ coef
    info = {
        "offset": float(coef[0]),
        "slope": float(coef[1]),
        "noise_sd": float(np.std(resid, ddof=2)) if n > 2 else float("nan"),
        "learning_amplitude": float("nan"),
    }
    zeros = np.zeros(n)
    components = {"base": base, "learning": zeros, "noise": zeros.copy(), "disturbance": disturbance,
                  "strategy_phase": phase}
    return EpisodeDraw(bolts, durations, info, components)


def _stack(draws: list[EpisodeDraw]) -> EpisodeDraws:
    def stack(values: list[Any]) -> FloatArray:
        return np.asarray(np.stack(values), dtype=np.float64)

    return EpisodeDraws(
        bolts=stack([d.bolts for d in draws]),
        durations=stack([d.durations for d in draws]),
        subject={k: np.array([d.subject[k] for d in draws]) for k in _SUBJECT_KEYS},
        components={k: stack([d.components[k] for d in draws]) for k in COMPONENTS},
    )
