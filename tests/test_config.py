"""Config reading: TOML errors with positions, --set overrides, every problem in one message."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import pytest
from pydantic import Field

from jahir_sim.config import StrictModel, apply_overrides, load_toml, validate
from jahir_sim.errors import InputError


class Human(StrictModel):
    noise_sd: float = Field(1.0, ge=0)
    steps: int = Field(30, gt=0)


class Demo(StrictModel):
    policy: Literal["kalman", "reactive"] = "kalman"
    human: Human = Human()


def test_every_problem_is_listed_with_path_value_and_rule() -> None:
    data = {"policy": "psychic", "human": {"noise_sd": -1, "steps": "many", "colour": "red"}}
    with pytest.raises(InputError) as info:
        validate(Demo, data, "s.toml")
    assert str(info.value).splitlines() == [
        "s.toml: 4 problems",
        "  policy: must be one of 'kalman' or 'reactive' (got 'psychic')",
        "  human.noise_sd: must be ≥ 0 (got -1)",
        "  human.steps: must be a whole number (got 'many')",
        "  human.colour: unknown key (allowed: noise_sd, steps)",
    ]


def test_overrides_go_through_the_same_validation() -> None:
    data = apply_overrides({"human": {"noise_sd": 1.0}}, ["human.noise_sd=2.5", "policy=reactive"])
    cfg = validate(Demo, data, "s.toml")
    assert cfg.human.noise_sd == 2.5 and cfg.policy == "reactive"
    with pytest.raises(InputError, match=r"human.noise_sd: must be ≥ 0 \(got -3\)"):
        validate(Demo, apply_overrides({}, ["human.noise_sd=-3"]), "s.toml")
    # the library names its argument; the command line passes its flag (tests/test_timing_mode.py)
    with pytest.raises(InputError, match=r"^overrides 'human': expected key.path=value, e.g. 'human.noise_sd=2'$"):
        apply_overrides({}, ["human"])
    with pytest.raises(InputError, match=r"^overrides 'policy.x=1': policy is a value, not a table$"):
        apply_overrides({"policy": "kalman"}, ["policy.x=1"])
    with pytest.raises(InputError, match=r"^--set 'human': expected key.path=value, e.g. --set human.noise_sd=2$"):
        apply_overrides({}, ["human"], "--set")


def test_toml_syntax_errors_name_file_line_and_column(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('policy = "kalman"\nhuman = {noise_sd = }\n')
    with pytest.raises(InputError, match=r"bad.toml: TOML syntax error: .*\(at line 2, column 21\)"):
        load_toml(bad)
    with pytest.raises(InputError, match=r"missing.toml: no such file"):
        load_toml(tmp_path / "missing.toml")
