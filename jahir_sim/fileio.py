"""Writing output files so that a failed or interrupted write never destroys what was there.

Every output (CSV, JSON, PNG) is written to a temporary file in the destination's directory and
then renamed over the destination (`os.replace` is atomic on POSIX and Windows). A crash halfway
leaves the old file intact and at most a stray `.<name>.*.tmp` next to it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from jahir_sim.errors import InputError

__all__ = ["atomic_open", "check_output_path", "read_text"]


def check_output_path(path: str | Path, flag: str = "--out", inputs: tuple[str | Path, ...] = ()) -> Path:
    """Refuse an output path that is a directory or one of the command's input files.

    Args:
        path: the output file.
        flag: the CLI flag the path came from, named in the message.
        inputs: the command's input files; writing over one of them would lose it.

    Returns:
        `path` as a `Path`.

    Raises:
        InputError: `path` is a directory or the same file as one of `inputs`.
    """
    out = Path(path)
    if out.is_dir():
        raise InputError(f"{flag} {out}: is a directory (give a file name, e.g. {out / 'out.csv'})")
    for src in inputs:
        src_path = Path(src)
        if out.exists() and src_path.exists() and out.resolve() == src_path.resolve():
            raise InputError(f"{flag} {out}: is the input file {src_path} (choose another output path)")
    return out


def read_text(path: str | Path, kind: str, missing_hint: str = "") -> str:
    """Read a user's UTF-8 text file (a byte-order mark is accepted), or raise one clear InputError.

    Args:
        path: the file.
        kind: what the file should be, for the directory message ("a CSV file", "a .toml file").
        missing_hint: appended to "no such file", e.g. " (write one with `jahir-sim fit ...`)".
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file{missing_hint}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not {kind}") from None
    except OSError as err:
        raise InputError(f"{path}: cannot read ({err.strerror})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise InputError(
            f"{path}:{line}: not UTF-8 text ({err.reason} at byte {err.start}); save it as UTF-8"
        ) from None


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", flag: str = "--out") -> Iterator[IO[str]]:
    """Open a temporary file next to `path` for writing; rename it onto `path` when the block succeeds.

    Args:
        path: the destination; its parent directories are created.
        mode: "w" (text, newline="" so `csv` controls line endings) is the only mode used so far.
        flag: named in the message when the directory cannot be written.

    Yields:
        The open temporary file. If the block raises, the temporary file is removed and `path`
        is left as it was.

    Raises:
        InputError: the destination directory cannot be created or written.
    """
    dest = Path(path)
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent)
    except OSError as err:
        raise InputError(f"{flag} {dest}: cannot write there ({err.strerror}); choose a writable path") from None
    tmp = Path(tmp_name)
    try:
        # mkstemp makes the file 0600; give it the permissions a plain open() would have.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        with os.fdopen(fd, mode, newline="", encoding="utf-8") as fh:
            yield fh
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
