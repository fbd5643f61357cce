"""The durations CSV: `subject,trial,step,bolts,duration` (+ any other columns, kept and ignored).

`trial` is the tower (1..6 in the paper), `step` the assembly step inside it (1..5), `bolts` the
step's complexity u, `duration` in seconds. A subject's sequence is its rows ordered by
(trial, step). Bad files raise `InputError` naming file, line and column.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from jahir_sim.errors import InputError

__all__ = ["REQUIRED_COLUMNS", "DurationTable", "read_csv", "write_csv"]

REQUIRED_COLUMNS: tuple[str, ...] = ("subject", "trial", "step", "bolts", "duration")


@dataclass
class DurationTable:
    """Rows of the durations CSV as column arrays, in file order.

    `extra` holds any other columns (as strings), so that `predict` can write them back.
    """

    subject: NDArray[np.str_]
    trial: NDArray[np.int64]
    step: NDArray[np.int64]
    bolts: NDArray[np.float64]
    duration: NDArray[np.float64]
    extra: dict[str, list[str]] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.subject)

    def subjects(self) -> list[str]:
        """Subject ids in order of first appearance."""
        _, idx = np.unique(self.subject, return_index=True)
        return [str(self.subject[i]) for i in sorted(idx)]

    def sequence_order(self, subject: str) -> NDArray[np.intp]:
        """Row indices of one subject's sequence, ordered by (trial, step)."""
        rows = np.flatnonzero(self.subject == subject)
        return rows[np.lexsort((self.step[rows], self.trial[rows]))]


def read_csv(path: str | Path) -> DurationTable:
    """Read and validate a durations CSV (see module docstring)."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except UnicodeDecodeError as err:
        raise InputError(f"{path}: not a UTF-8 text file ({err.reason} at byte {err.start})") from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None:
        raise InputError(f"{path}: empty file (need a header line {','.join(REQUIRED_COLUMNS)})")
    header = [h.strip() for h in header]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise InputError(
            f"{path}:1: missing column(s) {', '.join(missing)} (the header must have {','.join(REQUIRED_COLUMNS)})"
        )
    col = {name: header.index(name) for name in REQUIRED_COLUMNS}
    extra_names = [h for h in header if h not in REQUIRED_COLUMNS]
    cols: dict[str, list[str]] = {name: [] for name in header}
    for lineno, row in enumerate(reader, start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise InputError(f"{path}:{lineno}: {len(row)} fields, the header has {len(header)}")
        for name, value in zip(header, row, strict=True):
            cols[name].append(value.strip())
        _check_row(path, lineno, row, col)
    if not cols["subject"]:
        raise InputError(f"{path}: no data rows")
    table = DurationTable(
        subject=np.array(cols["subject"], dtype=str),
        trial=np.array([int(float(v)) for v in cols["trial"]], dtype=np.int64),
        step=np.array([int(float(v)) for v in cols["step"]], dtype=np.int64),
        bolts=np.array([float(v) for v in cols["bolts"]], dtype=np.float64),
        duration=np.array([float(v) for v in cols["duration"]], dtype=np.float64),
        extra={name: cols[name] for name in extra_names},
    )
    for s in table.subjects():
        n = len(np.unique(table.bolts[table.subject == s]))
        if n < 2:
            line = int(np.flatnonzero(table.subject == s)[0]) + 2
            raise InputError(
                f"{path}:{line}: column bolts: subject {s} has {n} distinct bolt count(s); "
                "a line needs at least 2 (add steps with other bolt counts or drop the subject)"
            )
    return table


def _check_row(path: Path, lineno: int, row: list[str], col: dict[str, int]) -> None:
    def where(name: str) -> str:
        return f"{path}:{lineno}:{col[name] + 1}: column {name}"

    if not row[col["subject"]].strip():
        raise InputError(f"{where('subject')}: empty subject id")
    for name in ("trial", "step"):
        v = row[col[name]].strip()
        try:
            f = float(v)
        except ValueError:
            raise InputError(f"{where(name)}: not a number ({v!r})") from None
        if not np.isfinite(f) or f != int(f):
            raise InputError(f"{where(name)}: must be a whole number ({v!r})")
    for name in ("bolts", "duration"):
        v = row[col[name]].strip()
        try:
            f = float(v)
        except ValueError:
            raise InputError(f"{where(name)}: not a number ({v!r})") from None
        if not np.isfinite(f):
            raise InputError(f"{where(name)}: must be finite ({v!r})")
        if f < 0:
            raise InputError(f"{where(name)}: must be ≥ 0 ({v!r})")


def write_csv(
    path: str | Path,
    table: DurationTable,
    columns: dict[str, NDArray[np.float64]] | None = None,
) -> None:
    """Write `table` (required columns, then its extra columns, then `columns`) to `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = columns or {}
    header = [*REQUIRED_COLUMNS, *table.extra, *columns]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for i in range(len(table)):
            w.writerow(
                [
                    table.subject[i],
                    int(table.trial[i]),
                    int(table.step[i]),
                    _num(table.bolts[i]),
                    repr(float(table.duration[i])),
                    *(vals[i] for vals in table.extra.values()),
                    *(repr(float(vals[i])) for vals in columns.values()),
                ]
            )


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))
