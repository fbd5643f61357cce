"""The normal distribution's CDF and its logarithm (`scipy.special.ndtr`, `log_ndtr`), with scipy
imported on first use: importing `scipy.special` costs ~0.2 s, which every sweep worker paid at
start-up even when its policy (kalman, pooled, fixed, reactive, oracle) never evaluates a CDF."""

from __future__ import annotations

import functools
from types import ModuleType
from typing import Any

from numpy.typing import ArrayLike

__all__ = ["log_ndtr", "ndtr"]


@functools.cache
def _special() -> ModuleType:
    import scipy.special

    return scipy.special


def ndtr(x: ArrayLike) -> Any:
    """Φ(x), the standard normal CDF (`scipy.special.ndtr`)."""
    return _special().ndtr(x)


def log_ndtr(x: ArrayLike) -> Any:
    """log Φ(x), accurate in the far left tail (`scipy.special.log_ndtr`)."""
    return _special().log_ndtr(x)
