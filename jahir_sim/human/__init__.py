"""The human: synthetic assembly durations (numpy only); later, the hand's behaviour in the cell."""

from __future__ import annotations

from jahir_sim.human.durations import (
    Cohort,
    Population,
    Preset,
    StepSample,
    Subject,
    available_presets,
    load_preset,
    sample_cohort,
    sample_tower,
)

__all__ = [
    "Cohort",
    "Population",
    "Preset",
    "StepSample",
    "Subject",
    "available_presets",
    "load_preset",
    "sample_cohort",
    "sample_tower",
]
