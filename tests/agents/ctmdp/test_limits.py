"""The CTMDP layer's limits: one located message before the work, never a hang or a traceback."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.cli import ROOT
from tlswarm.agents.ctmdp import limits
from tlswarm.agents.ctmdp.limits import LimitError
from tlswarm.agents.ctmdp.load import load_model
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError
from tlswarm.agents.ctmdp.synthesis import synthesize

TIMEOUT = 20


def model_json(rate: float | int = 1.0, states: int = 3) -> dict:
    return {
        "states": states,
        "initial": 0,
        "labels": {"goal": [2]},
        "transitions": [
            {"from": 0, "action": "a", "to": 1, "rate": rate},
            {"from": 0, "action": "a", "to": 2, "rate": 0.5},
            {"from": 0, "action": "b", "to": 2, "rate": 1.0},
            {"from": 1, "action": "a", "to": 2, "rate": 1.0},
            {"from": 2, "action": "s", "to": 2, "rate": 1.0},
        ],
    }


def csl(path: Path, formula: str, *flags: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", "csl", str(path), formula, *flags],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        cwd=ROOT,
    )


def one_line(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    ("rate", "words"),
    [
        (1e300, ["transitions[0]", "rate 1e+300", "from 0, action 'a', to 1", "outside"]),
        (5e-324, ["transitions[0]", "rate 5e-324", "outside"]),
        (2**63, ["U<=1", "E*t = 9.22e+18", "state 0, action 'a'", "--max-steps"]),
    ],
)
def test_extreme_rates_give_one_located_message(tmp_path, rate, words):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model_json(rate)))
    line = one_line(csl(path, "Pmax=? [F<=1 goal]"))
    assert str(path) in line or "formula 'Pmax=? [F<=1 goal]'" in line
    for w in words:
        assert w in line, (w, line)


@pytest.mark.parametrize("bound", ["1e22", "1e308", "1e7"])
def test_long_time_bounds_are_refused_before_the_work(tmp_path, bound):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model_json()))
    line = one_line(csl(path, f"Pmax=? [F<={bound} goal]"))
    assert f"formula 'Pmax=? [F<={bound} goal]'" in line
    assert "uniformisation steps" in line and "limit of 1e+06" in line
    assert "max_steps=" in line and "--max-steps" in line
    # nested operators are checked too
    line = one_line(csl(path, f"P>=0.5 [F<={bound} goal]"))
    assert "uniformisation steps" in line


def test_tiny_epsilon_is_refused(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model_json()))
    line = one_line(csl(path, "Pmax=? [F<=1 goal]", "--epsilon", "1e-300"))
    assert "epsilon 1e-300 is below 1e-12" in line


def test_a_trillion_states_is_one_message(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model_json(states=10**12)))
    line = one_line(csl(path, "Pmax=? [F<=1 goal]"))
    assert line.startswith(f"tlswarm csl: {path}: 'states' = 1,000,000,000,000 is more than")
    assert "--max-states" in line


def test_a_tiny_time_bound_is_the_t0_answer_within_e_t(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(model_json()))
    done = csl(path, "Pmax=? [F<=1e-300 goal]", "--json")  # the parser refuses subnormals
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["value"] == 0.0 and 0 < out["error_bound"] <= 2e-300
    m = CTMDP.from_json(model_json())
    r = synthesize(m, "Pmax=? [F<=1e-9 goal]", epsilon=1e-6)
    assert r.value == pytest.approx(1 - math.exp(-1e-9), abs=1e-15)  # action b: rate 1 to goal


def test_prism_and_drn_headers_and_rates(tmp_path):
    tra = tmp_path / "m.tra"
    tra.write_text("1000000000000 2\n0 1 1.0\n1 0 1.0\n")
    with pytest.raises(LimitError, match=r"m.tra, line 1: header: 1,000,000,000,000 states"):
        load_model(tra)
    tra.write_text("2 2\n0 1 1e300\n1 0 1.0\n")
    with pytest.raises(CTMDPError, match=r"m.tra, line 2: rate '1e300' is outside"):
        load_model(tra)
    drn = tmp_path / "m.drn"
    drn.write_text(
        "@type: CTMC\n@parameters\n\n@reward_models\n\n@nr_states\n1\n@model\n"
        "state 0 !1e-320 init\n\taction 0\n\t\t0 : 1e-320\n"
    )
    with pytest.raises(CTMDPError, match=r"m.drn, line 9: exit rate 1e-320 is outside"):
        load_model(drn)


def test_each_limit_has_a_keyword_that_raises_it(tmp_path):
    data = model_json()
    with pytest.raises(LimitError, match="more than the limit of 2 states"):
        CTMDP.from_json(data, max_states=2)
    with pytest.raises(LimitError, match="5 transitions are more than the limit of 4"):
        CTMDP.from_json(data, max_transitions=4)
    path = tmp_path / "m.json"
    path.write_text(json.dumps(data))
    with pytest.raises(LimitError, match="bytes"):
        load_model(path, max_transitions=1)  # 128 bytes allowed, the file has more
    assert load_model(path, max_states=3, max_transitions=5).n_states == 3
    m = CTMDP.from_json(data)
    with pytest.raises(LimitError, match=r"E\*t = 15 uniformisation steps"):
        synthesize(m, "Pmax=? [F<=10 goal]", max_steps=10)
    r = synthesize(m, "Pmax=? [F<=10 goal]", max_steps=15)
    assert 0.99 < r.value <= 1.0
    # decided states do not count: from the goal nothing is left to compute
    goal_only = CTMDP.from_json({**data, "initial": 2})
    assert synthesize(goal_only, 'Pmax=? [(!"goal" & false) U<=1e22 goal]').value == 1.0


def test_the_limits_are_above_the_benchmark_models():
    index = json.loads((ROOT / "benchmarks" / "ctmdp_models" / "index.json").read_text())
    for e in index:
        path = ROOT / "benchmarks" / "ctmdp_models" / f"{e['name']}.json"
        if not path.exists():
            continue
        m = load_model(path)
        assert m.max_exit_rate * e["t"] * 10 < limits.MAX_UNIF_STEPS, e["name"]
        assert m.n_states * 100 < limits.MAX_STATES
        rates = np.asarray(m.rates.data)
        assert rates.min() >= limits.MIN_RATE and rates.max() <= limits.MAX_RATE


@pytest.mark.parametrize("maximise", [True, False])
def test_tiny_time_bracket_holds_for_max_and_min(maximise):
    from tlswarm.agents.ctmdp.bounded import until_bounded

    m = CTMDP.from_json(model_json())
    goal = m.labels["goal"]
    safe = np.ones(m.n_states, dtype=bool)
    r = until_bounded(m, safe, goal, 1e-300, epsilon=1e-6, maximise=maximise)
    # reaching the goal needs a jump: the optimum lies in [0, E t] outside the goal
    assert r.lower[0] == 0.0 and r.upper[0] == pytest.approx(1.5e-300)
    assert r.values[2] == 1.0 and r.error_bound == pytest.approx(1.5e-300)
