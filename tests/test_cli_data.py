"""`jahir-sim fit` and `jahir-sim predict`: exit status, exact messages, outputs equal to the library."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from csv_cases import BAD_CASES, GOOD

from jahir_sim.cli import main
from jahir_sim.dataset import read_csv
from jahir_sim.timing.fit import fit_params, fit_table
from jahir_sim.timing.kalman import KalmanParams, run_filter

REPO = Path(__file__).resolve().parents[1]

FORMAT = "'a,b;c,d' (a 2×2 matrix, rows separated by ';') or 'a,d' (its diagonal)"
PARAMS = {"x0": [4.0, 1.5], "Q": [[0.5, 0.0], [0.0, 0.1]], "r": 2.0, "P0": [[1.0, 0.0], [0.0, 0.2]]}


def _write(path: Path, content: str | bytes) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(argv)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _cohort(rng: np.random.Generator, n_subjects: int = 5) -> list[dict[str, str]]:
    """Rows in shuffled order; subjects with different numbers of trials (unequal sequence lengths)."""
    rows = []
    for s in range(n_subjects):
        offset, slope = rng.normal(5.0, 1.0), rng.normal(1.5, 0.3)
        for t in range(1, 3 + s % 4):
            for k in range(1, 6):
                u = int(rng.integers(1, 6))
                z = offset + slope * u + rng.normal(0.0, 1.0)
                rows.append({"tag": f"r{s}{t}{k}", "subject": f"S{s}", "trial": str(t), "step": str(k),
                             "bolts": str(u), "duration": f"{abs(z):.3f}"})  # fmt: skip
    order = rng.permutation(len(rows))
    return [rows[i] for i in order]


def _write_rows(path: Path, rows: list[dict[str, str]]) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


@pytest.mark.parametrize("case", list(BAD_CASES))
@pytest.mark.parametrize("verb", ["fit", "predict"])
def test_bad_csv_exit_2_with_exact_one_line_message(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], verb: str, case: str
) -> None:
    content, expected = BAD_CASES[case]
    data = _write(tmp_path / "bad.csv", content)
    out = tmp_path / "out"
    argv = [verb, str(data), "--out", str(out)]
    if verb == "predict":
        argv += ["--params", str(_write(tmp_path / "p.json", json.dumps(PARAMS)))]
    status, stdout, stderr = _run(argv, capsys)
    assert status == 2
    assert stdout == ""
    assert stderr == f"jahir-sim {verb}: error: {expected.format(p=data)}\n"
    assert not out.exists()


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (None, "{p}: no such file (write one with `jahir-sim fit DATA.csv --out {p}`)"),
        ('{"x0": [1, 2], "Q": ', "{p}:1:21: not valid JSON (Expecting value)"),
        ("[1, 2]", "{p}: expected a JSON object with x0, Q, r, P0"),
        ('{"x0": [1, 2], "r": 1}', "{p}: missing key(s) Q (need x0, Q, r; P0 optional)"),
        ('{"x0": [1, 2, 3], "Q": [[1, 0], [0, 1]], "r": 1}',
         "{p}: x0: must be 2 numbers [offset, slope] (got shape (3,))"),
        ('{"x0": [1, 2], "Q": [[1, 0], [0, 1]], "r": -1}', "{p}: r: must be a finite number > 0 (got -1.0)"),
        ('{"x0": [1, 2], "Q": [[1, 2], [0, 1]], "r": 1}',
         "{p}: Q: must be a finite symmetric matrix (got [[1.0, 2.0], [0.0, 1.0]])"),
        ('{"x0": ["a", 2], "Q": [[1, 0], [0, 1]], "r": 1}', "{p}: x0: must be numbers, not str (got ['a', 2])"),
        ('{"x0": [1, NaN], "Q": [[1, 0], [0, 1]], "r": 1}', "{p}: x0: must be finite numbers (got [1.0, nan])"),
        # strict numbers: a bool or a string is not a number (it was read as 1.0 / 2.0)
        ('{"x0": [1, 2], "Q": [[1, 0], [0, 1]], "r": true}', "{p}: r: must be numbers, not bool (got True)"),
        ('{"x0": [1, 2], "Q": [[1, 0], [0, 1]], "r": "2"}', "{p}: r: must be numbers, not str (got '2')"),
        ('{"x0": [1, 2], "Q": [[1, 0], [0, false]], "r": 1}',
         "{p}: Q: must be numbers, not bool (got [[1, 0], [0, False]])"),
        # a Q of 1e308 gave NaN predictions with numpy overflow warnings
        ('{"x0": [1, 2], "Q": [[1e308, 0], [0, 1]], "r": 1}',
         "{p}: Q: entries must be ≤ 1e+100 in magnitude, larger ones overflow the filter's arithmetic "
         "(got [[1e+308, 0.0], [0.0, 1.0]])"),
        ('{"x0": [1, 2], "Q": [[1, 0], [0, 1]], "r": 1e300}', "{p}: r: must be ≤ 1e+100 (got 1e+300)"),
        ("[" * 100000 + "]" * 100000, "{p}: nested too deeply to read (arrays/objects inside each other); "
         "is it the right file?"),
        (b"\xff{}", "{p}:1: not UTF-8 text (invalid start byte at byte 0); save it as UTF-8"),
        ("dir", "{p}: is a directory, not a params JSON file"),
    ],
)  # fmt: skip
def test_bad_params_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: str | bytes | None, expected: str
) -> None:
    data = _write(tmp_path / "d.csv", GOOD)
    params = tmp_path / "params.json"
    if content == "dir":
        params.mkdir()
    elif isinstance(content, bytes):
        params.write_bytes(content)
    elif content is not None:
        params.write_text(content)
    status, stdout, stderr = _run(["predict", str(data), "--params", str(params), "--out", str(tmp_path / "o")], capsys)
    assert (status, stdout) == (2, "")
    assert stderr == f"jahir-sim predict: error: {expected.format(p=params)}\n"


@pytest.mark.parametrize(
    ("p0", "expected"),
    [
        ("x", "--p0: not numbers (got 'x'); write " + FORMAT),
        ("1,2,3", "--p0: not a 2×2 matrix (got '1,2,3'); write " + FORMAT),
        ("1,2;3", "--p0: not a 2×2 matrix (got '1,2;3'); write " + FORMAT),
        ("1,2;3,4", "--p0: must be a finite symmetric matrix (got [[1.0, 2.0], [3.0, 4.0]])"),
        ("-1,1", "--p0: must be positive semi-definite (got [[-1.0, 0.0], [0.0, 1.0]])"),
        ("inf,1", "--p0: must be a finite symmetric matrix (got [[inf, 0.0], [0.0, 1.0]])"),
    ],
)  # fmt: skip
def test_bad_p0_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str], p0: str, expected: str) -> None:
    data = _write(tmp_path / "d.csv", GOOD)
    status, stdout, stderr = _run(["fit", str(data), "--out", str(tmp_path / "p.json"), f"--p0={p0}"], capsys)
    assert (status, stdout) == (2, "")
    assert stderr == f"jahir-sim fit: error: {expected}\n"


def test_out_must_not_be_an_input_or_a_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = _write_rows(tmp_path / "d.csv", _cohort(np.random.default_rng(1)))
    before = data.read_bytes()
    status, _, stderr = _run(["fit", str(data), "--out", str(data)], capsys)
    assert status == 2
    assert stderr == f"jahir-sim fit: error: --out {data}: is the input file {data} (choose another output path)\n"
    assert data.read_bytes() == before
    params = _write(tmp_path / "p.json", json.dumps(PARAMS))
    status, _, stderr = _run(["predict", str(data), "--params", str(params), "--out", str(params)], capsys)
    assert status == 2
    assert stderr == (
        f"jahir-sim predict: error: --out {params}: is the input file {params} (choose another output path)\n"
    )
    status, _, stderr = _run(["fit", str(data), "--out", str(tmp_path)], capsys)
    assert status == 2
    hint = tmp_path / "out.csv"
    assert stderr == f"jahir-sim fit: error: --out {tmp_path}: is a directory (give a file name, e.g. {hint})\n"


def test_failed_fit_keeps_the_previous_params(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = _write(tmp_path / "params.json", "previous\n")
    bad = _write(tmp_path / "bad.csv", GOOD + "A,2,1,3,-1\n")
    assert _run(["fit", str(bad), "--out", str(out)], capsys)[0] == 2
    assert out.read_text() == "previous\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "params.json"]


def test_fit_warns_on_stderr_and_writes_what_was_skipped(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = (
        "subject,trial,step,bolts,duration\n"
        "A,1,1,1,3\nA,1,2,2,4\nA,2,1,1,5\nA,2,2,2,8\n"
        "B,1,1,1,2\nB,1,2,3,6\nB,2,1,1,4\nB,2,2,3,6\n"
        "C,1,1,1,1\nC,1,2,2,2\nC,2,1,1,1\nC,2,2,2,2\nC,3,1,2,5\nC,3,2,2,6\n"
        "D,1,1,1,4\nD,1,2,3,9\nD,1,3,2,6\n"
    )
    data = _write(tmp_path / "d.csv", text)
    out = tmp_path / "params.json"
    status, stdout, stderr = _run(["fit", str(data), "--out", str(out), "--p0", "2,0.5;0.5,1"], capsys)
    assert status == 0
    assert stderr.splitlines() == [
        f"jahir-sim fit: warning: {data}: subject C trial 3: skipped for Q (only 1 distinct bolt count (2) in its "
        "2 row(s); a per-trial line needs 2)",
        f"jahir-sim fit: warning: {data}: subject D: left out of Q's median (1 usable trial(s), a variance over "
        "trials needs 2)",
    ]
    doc = json.loads(out.read_text())
    table = read_csv(data)
    ref = fit_table(table.subject, table.trial, table.step, table.bolts, table.duration, P0=[[2, 0.5], [0.5, 1]])
    assert doc == {**json.loads(json.dumps(ref.to_dict())), "data": str(data)}
    assert doc["P0"] == [[2.0, 0.5], [0.5, 1.0]]
    assert doc["subjects_in_Q"] == ["A", "B", "C"] and doc["subjects_in_r"] == ["A", "B", "C", "D"]
    assert [t["trial"] for t in doc["skipped_trials"]] == [3]
    lines = stdout.splitlines()
    assert lines[0] == f"fit 17 rows of 4 subject(s) from {data} → {out}"
    assert lines[-1] == "  skipped: 1 trial(s), 1 subject median(s) (see warnings)"


def test_fit_then_predict_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = _cohort(np.random.default_rng(7))
    data = _write_rows(tmp_path / "cohort.csv", rows)
    params_path = tmp_path / "out" / "params.json"
    pred_path = tmp_path / "out" / "pred.csv"
    status, stdout, stderr = _run(["fit", str(data), "--out", str(params_path)], capsys)
    assert (status, stderr) == (0, "")
    table = read_csv(data)
    ref = fit_params(table.subject, table.trial, table.bolts, table.duration)
    params = KalmanParams.load(params_path)
    for name in ("x0", "Q", "P0"):
        np.testing.assert_array_equal(getattr(params, name), getattr(ref.params, name))
    assert params.r == ref.params.r

    status, stdout, stderr = _run(["predict", str(data), "--params", str(params_path), "--out", str(pred_path)], capsys)
    assert (status, stderr) == (0, "")
    assert stdout.startswith(f"predicted {len(rows)} rows of 5 subject(s) from {data}")
    with pred_path.open(newline="") as fh:
        pred = list(csv.DictReader(fh))
    assert list(pred[0]) == [*rows[0], "predicted", "sigma", "sigma_total"]
    # every input column, in input row order (numbers as numbers: "12.600" is written back as 12.6)
    numeric = ("trial", "step", "bolts", "duration")
    for r_in, r_out in zip(rows, pred, strict=True):
        assert {k: r_out[k] for k in ("tag", "subject")} == {k: r_in[k] for k in ("tag", "subject")}
        assert [float(r_out[k]) for k in numeric] == [float(r_in[k]) for k in numeric]
    assert len(pred) == len(rows)

    # Each subject alone through run_filter, in (trial, step) order: equals the batched, padded run.
    got = {name: np.array([float(r[name]) for r in pred]) for name in ("predicted", "sigma", "sigma_total")}
    for s in table.subjects():
        idx = table.sequence_order(s)
        alone = run_filter(ref.params, table.bolts[idx], table.duration[idx])
        for name in ("predicted", "sigma", "sigma_total"):
            np.testing.assert_allclose(got[name][idx], getattr(alone, name), rtol=1e-15, atol=0)
    assert np.all(got["sigma_total"] > got["sigma"])
    np.testing.assert_allclose(got["sigma_total"] ** 2 - got["sigma"] ** 2, ref.params.r, rtol=1e-9)

    # predicting from the predictions replaces the three columns rather than adding copies
    again = tmp_path / "out" / "pred2.csv"
    assert _run(["predict", str(pred_path), "--params", str(params_path), "--out", str(again)], capsys)[0] == 0
    assert again.read_text() == pred_path.read_text()


def test_python_m_prints_one_line_and_no_traceback(tmp_path: Path) -> None:
    bad = _write(tmp_path / "bad.csv", GOOD + "A,2,1,3,-1\n")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-m", "jahir_sim", "fit", str(bad), "--out", str(tmp_path / "p.json")],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=60,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr == f"jahir-sim fit: error: {bad}:4:5: column duration: must be ≥ 0 (got '-1')\n"
    assert "Traceback" not in proc.stderr


def test_unfittable_file_names_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = _write(tmp_path / "d.csv", "subject,trial,step,bolts,duration\nA,1,1,1,3\nA,1,2,2,5\nB,1,1,1,2\nB,1,2,3,7\n")
    status, stdout, stderr = _run(["fit", str(data), "--out", str(tmp_path / "p.json")], capsys)
    assert (status, stdout) == (2, "")
    assert stderr == (
        f"jahir-sim fit: error: {data}: no subject has 2 trials with ≥ 2 distinct bolt counts each, so Q cannot be "
        "estimated; record more trials per subject with varied bolt counts\n"
    )
    assert not (tmp_path / "p.json").exists()


def test_p0_diagonal_form(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = _write_rows(tmp_path / "d.csv", _cohort(np.random.default_rng(2)))
    out = tmp_path / "p.json"
    assert _run(["fit", str(data), "--out", str(out), "--p0", "3,0.25"], capsys)[0] == 0
    assert json.loads(out.read_text())["P0"] == [[3.0, 0.0], [0.0, 0.25]]


def test_bad_flags_anywhere_are_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    from jahir_sim.cli import main as cli_main

    for argv, line in [
        (["fit"], "jahir-sim fit: error: the following arguments are required: DATA.csv, --out; "
                  "see jahir-sim fit --help"),
        (["predict", "x.csv", "--params", "p.json", "--out", "o.csv", "--bogus"],
         "jahir-sim: error: unrecognized arguments: --bogus; see jahir-sim --help"),
        (["no-such-verb"], "jahir-sim: error: argument COMMAND: invalid choice: 'no-such-verb'"),
    ]:
        with pytest.raises(SystemExit) as info:
            cli_main(argv)
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith(line) and err.count("\n") == 1, err


def test_closed_stdout_pipe_loses_nothing(tmp_path: Path) -> None:
    """`jahir-sim run … | head`: the reader goes away; no traceback, and the JSON is still written."""
    out = tmp_path / "o.json"
    env = {**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}  # every line its own write
    proc = subprocess.Popen(
        [sys.executable, "-m", "jahir_sim", "run", str(REPO / "scenarios" / "nominal.toml"), "--mode", "timing",
         "--json", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # like `| head -0`: gone before the first line (the interpreter takes ~1 s to start)
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0, stderr
    assert "Traceback" not in stderr and "BrokenPipe" not in stderr
    assert len(json.loads(out.read_text())["steps"]) == 30
