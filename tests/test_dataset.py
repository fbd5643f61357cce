"""The durations CSV: every refusal with its exact message, and faithful round trips."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from csv_cases import BAD_CASES, HEADER  # tests/csv_cases.py, shared with test_cli_data

from jahir_sim.dataset import DurationTable, read_csv, write_csv
from jahir_sim.errors import InputError


def _write(tmp_path: Path, content: str | bytes) -> Path:
    path = tmp_path / "d.csv"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_file_is_refused_with_exact_message(tmp_path: Path, case: str) -> None:
    content, expected = BAD_CASES[case]
    path = _write(tmp_path, content)
    with pytest.raises(InputError) as err:
        read_csv(path)
    assert str(err.value) == expected.format(p=path)


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError) as err:
        read_csv(tmp_path / "nope.csv")
    assert str(err.value) == f"{tmp_path / 'nope.csv'}: no such file"
    with pytest.raises(InputError) as err:
        read_csv(tmp_path)
    assert str(err.value) == f"{tmp_path}: is a directory, not a CSV file"


def test_read_keeps_order_extra_columns_and_accepts_bom_and_spaces(tmp_path: Path) -> None:
    text = (
        "\ufeffnote, duration,subject,bolts,trial,step\n"
        "first, 3.5 ,A,1,1,1\n\nsecond,5,A,2.5,1,2\nthird,6,B,1,1,1\nfourth,8,B,3,1,2\n"
    )
    t = read_csv(_write(tmp_path, text))
    assert len(t) == 4
    assert t.subject.tolist() == ["A", "A", "B", "B"]
    assert t.trial.tolist() == [1, 1, 1, 1] and t.step.tolist() == [1, 2, 1, 2]
    np.testing.assert_array_equal(t.bolts, [1.0, 2.5, 1.0, 3.0])
    np.testing.assert_array_equal(t.duration, [3.5, 5.0, 6.0, 8.0])
    assert t.extra == {"note": ["first", "second", "third", "fourth"]}
    assert t.columns == ["note", "duration", "subject", "bolts", "trial", "step"]
    assert t.subjects() == ["A", "B"]


def test_sequence_order_is_trial_then_step(tmp_path: Path) -> None:
    text = f"{HEADER}\nA,2,1,1,4\nA,1,2,2,5\nB,1,1,1,2\nA,1,1,3,6\nB,1,2,2,3\nA,2,2,2,7\n"
    t = read_csv(_write(tmp_path, text))
    assert t.subjects() == ["A", "B"]
    assert t.sequence_order("A").tolist() == [3, 1, 0, 5]
    assert t.sequence_order("B").tolist() == [2, 4]


def test_round_trip_keeps_columns_values_and_order(tmp_path: Path) -> None:
    text = 'note,subject,trial,step,bolts,duration\nx,A,1,1,1,3.25\n"a,b",A,1,2,2,5\nz,A,2,1,3,0.1\n'
    t = read_csv(_write(tmp_path, text))
    out = tmp_path / "sub" / "out.csv"
    write_csv(out, t, {"predicted": np.array([1.0, np.nan, 1 / 3])})
    lines = out.read_text(encoding="utf-8").splitlines()
    assert lines == [
        "note,subject,trial,step,bolts,duration,predicted",
        "x,A,1,1,1,3.25,1.0",
        '"a,b",A,1,2,2,5,nan',
        f"z,A,2,1,3,0.1,{1 / 3!r}",
    ]
    back = read_csv(out)
    for name in ("subject", "trial", "step", "bolts", "duration"):
        np.testing.assert_array_equal(getattr(back, name), getattr(t, name))
    assert back.extra["note"] == t.extra["note"]
    assert back.extra["predicted"][2] == repr(1 / 3)


def test_write_replaces_an_existing_extra_column_in_place(tmp_path: Path) -> None:
    t = read_csv(_write(tmp_path, f"{HEADER},predicted,tag\nA,1,1,1,3,99,u\nA,1,2,2,5,98,v\n"))
    out = tmp_path / "o.csv"
    write_csv(out, t, {"predicted": np.array([1.5, 2.5]), "sigma": np.array([0.5, 0.25])})
    assert out.read_text().splitlines() == [
        f"{HEADER},predicted,tag,sigma",
        "A,1,1,1,3,1.5,u,0.5",
        "A,1,2,2,5,2.5,v,0.25",
    ]


def test_failed_write_leaves_the_old_file_and_no_temp(tmp_path: Path) -> None:
    t = DurationTable(
        subject=np.array(["A", "A"]),
        trial=np.array([1, 1]),
        step=np.array([1, 2]),
        bolts=np.array([1.0, 2.0]),
        duration=np.array([3.0, 4.0]),
    )
    out = tmp_path / "o.csv"
    out.write_text("precious\n")
    with pytest.raises(ValueError, match="column 'predicted' has 1 values for 2 rows"):
        write_csv(out, t, {"predicted": np.array([1.0])})

    # A failure halfway through the rows (here: an extra column one value short) must leave the old file.
    broken = DurationTable(t.subject, t.trial, t.step, t.bolts, t.duration, extra={"note": ["only one"]})
    with pytest.raises(IndexError):
        write_csv(out, broken)
    assert out.read_text() == "precious\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o.csv"]
    write_csv(out, t)
    assert out.read_text().splitlines() == [HEADER, "A,1,1,1,3", "A,1,2,2,4"]
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask  # like open(), not mkstemp's 0600
