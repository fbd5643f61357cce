"""How the caller names `run_sweep`'s arguments in error messages.

The library speaks of its own parameters (`out`, `resume=True`, …); the command line passes its
flags (`jahir_sim.commands.sweep`: `--out`, `--resume`, …), so the same check gives
"out results: directory is not empty; add resume=True …" to a Python caller and
"--out results: directory is not empty; add --resume …" on the command line.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ArgNames:
    """The words a message uses for each argument (Python's by default)."""

    out: str = "out"
    resume: str = "resume=True"
    workers: str = "workers"
    backend: str = "backend"
    scheduler: str = "scheduler"
    episode_fn: str = "episode_fn"


PYTHON_NAMES = ArgNames()


#: Names the episode functions had before the `episode/` package (sweep folders and scripts written
#: with them keep working; `sweep.json` records the current name).
LEGACY_EPISODE_FNS = {"jahir_sim.episodes:run_batch": "jahir_sim.episode:run_batch"}


def canonical_episode_fn(name: str) -> str:
    """The current name of an episode function (an old name of a shipped one mapped to today's)."""
    return LEGACY_EPISODE_FNS.get(name, name)
