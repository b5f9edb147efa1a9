"""`tlswarm calibrate`: the command module on the DICE scenario (rates, MODEL.json, errors)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.load import load_model
from tlswarm.agents.ctmdp.synthesis import synthesize
from tlswarm.coordinator.commands import calibrate

ROOT = Path(__file__).resolve().parents[2]
DICE = str(ROOT / "examples" / "dice" / "dice.toml")


def test_calibrate_writes_rates_and_a_model_csl_reads(tmp_path, capsys):
    model_path, rates_path = tmp_path / "m.json", tmp_path / "r.json"
    argv = [DICE, "--primitives", "200", "--door-minutes", "200", "--seed", "3"]
    code = calibrate.main([*argv, "--out", str(model_path), "--rates", str(rates_path)])
    assert code == 0
    out = capsys.readouterr().out
    assert "success, intersection" in out and "door d8 closes" in out
    rates = json.loads(rates_path.read_text())
    # the example's world has fixed crossing times: 3 moves of 20/3 s at an intersection
    assert rates["success"]["intersection"]["rate"] == pytest.approx(3.0)
    assert set(rates["door_rates"]) == set(dice.REDUCED_DOORS)
    for name, r in rates["door_rates"].items():
        assert r["open_rate"]["lo"] <= r["open_rate"]["rate"] <= r["open_rate"]["hi"], name
    model = load_model(str(model_path))
    assert model.n_states == 27 * 16
    spec = dice.load_specs(ROOT / "examples" / "dice" / "specs.csl")[0]
    value = synthesize(model, spec, epsilon=1e-4).value
    assert 0.3 < value < 0.9
    # seeded: the same arguments give the same estimates
    assert calibrate.main([*argv, "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["success"] == rates["success"] and again["door_rates"] == rates["door_rates"]


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--primitives", "0"], "--primitives"),
        (["--door-minutes", "-1"], "--door-minutes"),
        (["--door-minutes", "nan"], "--door-minutes"),
        (["--seed", "-4"], "--seed"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(argv, words, capsys):
    code = calibrate.main([DICE, *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and words in err and len(err.splitlines()) == 1


def test_a_scenario_that_is_not_dice_exits_2(capsys):
    code = calibrate.main([str(ROOT / "examples" / "noisy.toml"), "--primitives", "5"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "DICE layout" in err and len(err.splitlines()) == 1


def test_a_missing_file_exits_2_through_python_m(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator.commands.calibrate", str(tmp_path / "x.toml")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "no such scenario file" in proc.stderr and "Traceback" not in proc.stderr
