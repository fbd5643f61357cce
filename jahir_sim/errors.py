"""Exceptions shared by the whole package.

`InputError` is the one type for bad user input (a CSV, a scenario file, a CLI flag): its message
names the file/field and the value and says what is allowed. The CLI turns it into a one-line
message and exit status 2, without a traceback.
"""

from __future__ import annotations

from typing import Any

__all__ = ["EXIT_INPUT", "MAX_ECHO", "InputError", "PhysicsError", "problems_message", "short_repr", "shorten_line"]

EXIT_INPUT = 2


class InputError(ValueError):
    """Bad user input. The message must say where (file:line:column or dotted field) and why."""


class PhysicsError(RuntimeError):
    """MuJoCo reported a warning (divergence, contact buffer full, ...) during a rollout."""


#: Longest echo of a value given in a message (a 200,000-entry list is not repeated back in full).
MAX_ECHO = 120


def short_repr(value: Any, limit: int = MAX_ECHO) -> str:
    """`repr(value)`, shortened in the middle to about `limit` characters (saying how long it was)."""
    text = repr(value)
    if len(text) <= limit:
        return text
    size = f", {len(value)} items" if isinstance(value, list | tuple | dict) else ""
    return f"{text[: limit // 2]} … {text[-limit // 4:]} ({len(text)} characters{size})"


def shorten_line(line: str, limit: int = 1000) -> str:
    """A message line cut in the middle to at most about `limit` characters."""
    if len(line) <= limit:
        return line
    return f"{line[: limit // 2]} … [{len(line) - limit} characters left out] … {line[-limit // 4:]}"


def problems_message(source: str, problems: list[str]) -> str:
    """The message for a file's problems: one line `source: key: what` for a single problem, else
    `source: N problems` and one indented `  key: what` line per problem (all of them at once)."""
    items = [p.strip() for p in problems]
    if len(items) == 1:
        return f"{source}: {items[0]}"
    return f"{source}: {len(items)} problems\n" + "\n".join(f"  {p}" for p in items)
