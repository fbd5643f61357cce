"""Exceptions shared by the whole package.

`InputError` is the one type for bad user input (a CSV, a scenario file, a CLI flag): its message
names the file/field and the value and says what is allowed. The CLI turns it into a one-line
message and exit status 2, without a traceback.
"""

from __future__ import annotations

__all__ = ["EXIT_INPUT", "InputError", "PhysicsError"]

EXIT_INPUT = 2


class InputError(ValueError):
    """Bad user input. The message must say where (file:line:column or dotted field) and why."""


class PhysicsError(RuntimeError):
    """MuJoCo reported a warning (divergence, contact buffer full, ...) during a rollout."""
