"""jahir_sim: a MuJoCo simulation of the JAHIR hand-over cell (Huber et al., "When to assist?")."""

from __future__ import annotations

__all__ = ["__version__"]
__version__ = "0.1.0"
