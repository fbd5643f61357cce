"""`jahir-sim cohort` and `jahir-sim replicate` from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jahir_sim.cli import main
from jahir_sim.dataset import read_csv
from jahir_sim.human.durations import load_preset, sample_cohort
from jahir_sim.replicate import STATISTICS


def test_cohort_writes_a_csv_that_reads_back_to_the_generator_output(tmp_path: Path) -> None:
    out = tmp_path / "cohort.csv"
    assert main(["cohort", "--preset", "paper", "--seed", "7", "--out", str(out)]) == 0
    table = read_csv(out)
    preset = load_preset("paper")
    c = sample_cohort(preset.population, 23, 6, 5, np.random.default_rng(7))
    assert len(table) == 23 * 6 * 5
    assert table.subjects()[:2] == ["s01", "s02"]
    np.testing.assert_array_equal(table.duration, c.duration.reshape(-1))  # repr round-trips exactly
    np.testing.assert_array_equal(table.bolts, c.bolts.reshape(-1))
    np.testing.assert_array_equal(table.trial, np.repeat(np.tile(np.arange(1, 7), 23), 5))
    np.testing.assert_array_equal(table.step, np.tile(np.arange(1, 6), 23 * 6))
    assert list(table.extra) == ["strategy_phase", "learning", "noise", "disturbance"]
    np.testing.assert_array_equal(np.array(table.extra["disturbance"], dtype=float), c.disturbance.reshape(-1))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["replicate", "--preset", "nope"], "--preset: unknown preset 'nope' (available: paper; or a .json path)"),
        (["replicate", "--cohorts", "0"], "--cohorts: must be a whole number ≥ 1 (got 0)"),
        (["replicate", "--seed", "-3"], "--seed: must be a whole number ≥ 0 (got -3)"),
        (["cohort", "--preset", "nope", "--out", "x.csv"], "--preset: unknown preset 'nope'"),
        (["cohort", "--subjects", "0", "--out", "x.csv"], "--subjects: must be a whole number 1..1000000 (got 0)"),
        (["cohort", "--preset", "missing.json", "--out", "x.csv"], "--preset: no such file missing.json"),
    ],
)
def test_bad_flags_exit_2_with_a_message(argv: list[str], message: str, capsys: pytest.CaptureFixture[str],
                                         tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err
    assert not (tmp_path / "x.csv").exists()


def test_replicate_writes_json_and_four_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["replicate", "--cohorts", "2", "--seed", "3", "--json", str(tmp_path / "t.json"),
            "--figures", str(tmp_path / "figs")]
    assert main(argv) == 0
    d = json.loads((tmp_path / "t.json").read_text())
    assert list(d["statistics"]) == list(STATISTICS)
    assert set(d["statistics"]["r2_kalman"]) == {"mean", "std", "paper"}
    assert d["statistics"]["relative_accuracy"]["paper"] == 0.1803
    assert d["cohorts"] == 2 and d["seed"] == 3 and d["preset"] == "paper"
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["fig3_duration_vs_bolts.png", "fig5_rms_per_step.png", "fig6_single_subject.png",
                     "fig7_disturbance.png"]
    for name in names:
        assert (tmp_path / "figs" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "R² Kalman, steps 3–30" in capsys.readouterr().out
