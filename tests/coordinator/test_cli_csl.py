"""`tlswarm csl`: the JSON contract, human output, and exit 2 with one message on bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
RACE = ROOT / "examples" / "ctmdp" / "race.json"
GRID = ROOT / "examples" / "ctmdp" / "grid_5x5.json"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator.cli", "csl", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )


def _switch_value(r):
    r1 = math.log(2) / 3
    return 0.5 * (1 - math.exp(-3 * r)) if r <= r1 else 1 - 0.75 * math.exp(-(r - r1))


def test_json_output_for_time_bounded_until():
    out = _run(RACE, "Pmax=? [!fail U<=1 goal]", "--json", "--epsilon", "1e-5")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data) >= {"value", "values", "policy", "epsilon", "method"}
    assert data["method"] == "unif" and data["epsilon"] == 1e-5
    assert data["value"] == pytest.approx(_switch_value(1.0), abs=1e-5)
    assert data["values"][1] == 1.0 and data["values"][2] == 0.0
    pol = data["policy"]
    assert pol["kind"] == "piecewise"
    first, last = pol["actions"][0][0], pol["actions"][-1][0]
    assert (first, last) == ("risky", "safe")
    assert pol["remaining_time"][0][0] == 0.0 and pol["remaining_time"][-1][1] == 1.0


def test_json_output_for_long_run_and_discretisation():
    out = _run(GRID, "Smax=? [!avoid]", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert data["policy"]["kind"] == "stationary" and len(data["values"]) == 25
    assert 0 <= data["value"] <= 1
    out = _run(
        RACE, "Pmax=? [F<=0.5 goal]", "--json", "--method", "discretise", "--epsilon", "1e-3"
    )
    data = json.loads(out.stdout)
    assert data["method"] == "discretise"
    assert data["value"] == pytest.approx(_switch_value(0.5), abs=1e-3)


def test_human_output_and_boolean_formula():
    out = _run(RACE, "P>=0.6 [F<=1 goal]")
    assert out.returncode == 0, out.stderr
    assert "satisfied" in out.stdout and "risky" in out.stdout
    out = _run(RACE, "P>=0.9 [F<=1 goal]", "--json")
    assert json.loads(out.stdout)["value"] is False


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        ((RACE, "Pmax=? [F<=1 goal"), "at column 18"),
        ((RACE, "Pmax=? [F<=1 nowhere]"), "unknown label 'nowhere'"),
        ((RACE, "Pmax=? [F<=1 goal]", "--method", "magic"), "unknown method 'magic'"),
        ((RACE, "Pmax=? [F<=1 goal]", "--epsilon", "2"), "--epsilon"),
        ((ROOT / "no_such_model.json", "Pmax=? [F goal]"), "cannot read model"),
    ],
)
def test_bad_input_exits_2_with_one_message(args, fragment):
    out = _run(*args)
    assert out.returncode == 2
    assert out.stdout == ""
    assert fragment in out.stderr and "Traceback" not in out.stderr
    assert out.stderr.startswith("tlswarm csl: ")


def test_bad_model_and_non_uniform_discretisation(tmp_path):
    bad = tmp_path / "m.json"
    bad.write_text(
        json.dumps(
            {
                "states": 2,
                "transitions": [
                    {"from": 0, "action": "a", "to": 1, "rate": -1},
                    {"from": 1, "action": "a", "to": 1, "rate": 1},
                ],
            }
        )
    )
    out = _run(bad, "Pmax=? [F<=1 true]")
    assert out.returncode == 2 and "transitions[0]" in out.stderr and "-1" in out.stderr
    skew = tmp_path / "skew.json"
    skew.write_text(
        json.dumps(
            {
                "states": 2,
                "labels": {"g": [1]},
                "transitions": [
                    {"from": 0, "action": "a", "to": 1, "rate": 1},
                    {"from": 0, "action": "b", "to": 1, "rate": 2},
                    {"from": 1, "action": "a", "to": 1, "rate": 1},
                ],
            }
        )
    )
    out = _run(skew, "Pmax=? [F<=1 g]", "--method", "discretise")
    assert out.returncode == 2 and "state 0 is not locally uniform" in out.stderr
    out = _run(skew, "Pmax=? [F<=1 g]", "--json")
    assert out.returncode == 0
    assert json.loads(out.stdout)["value"] == pytest.approx(1 - math.exp(-2), abs=1e-6)


EXAMPLE = ROOT / "examples" / "ctmdp" / "example_3_2.json"


def test_seed_examples_print_their_policies_and_the_scheduler_class():
    out = _run(EXAMPLE, "Pmax=? [X<=4 !(a & b)]")
    assert out.returncode == 0, out.stderr
    assert "policy (stationary): s0: beta, s1: alpha, s2: gamma, s3: gamma" in out.stdout
    assert "scheduler: late: the action may switch at any time" in out.stdout
    out = _run(EXAMPLE, "Pmax=? [F<=5 a]", "--json")
    data = json.loads(out.stdout)
    assert data["scheduler"].startswith("late")
    assert {tuple(a[:2]) for a in data["policy"]["actions"]} == {("beta", "beta")}


def test_drn_and_prism_explicit_models_by_extension(tmp_path):
    drn = tmp_path / "race.drn"
    # DRN has no CTMDP type: a CTMC here (Markov automata in tests/agents/ctmdp)
    drn.write_text(
        "@type: CTMC\n@model\nstate 0 !2 init\n\taction __NOLABEL__\n\t\t1 : 2\n"
        "state 1 !1 goal\n\taction __NOLABEL__\n\t\t1 : 1\n"
    )
    out = _run(drn, "Pmax=? [F<=1 goal]", "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["value"] == pytest.approx(1 - math.exp(-2), abs=1e-6)
    tra = tmp_path / "race.tra"
    lines = ["3 4 6"]
    entries = [(0, "risky", 1, 1.5), (0, "risky", 2, 1.5), (0, "safe", 1, 1.0)]
    entries.append((0, "safe", 0, 2.0))
    for s, a, d, r in entries:
        lines.append(f"{s} {0 if a == 'risky' else 1} {d} {r} {a}")
    lines += ["1 0 1 1.0 stay", "2 0 2 1.0 stay"]
    tra.write_text("\n".join(lines) + "\n")
    (tmp_path / "race.lab").write_text('0="init" 1="goal" 2="fail"\n0: 0\n1: 1\n2: 2\n')
    a = json.loads(_run(tra, "Pmax=? [!fail U<=1 goal]", "--json").stdout)
    b = json.loads(_run(RACE, "Pmax=? [!fail U<=1 goal]", "--json").stdout)
    assert a["values"] == b["values"] and a["policy"] == b["policy"]
    (tmp_path / "bad.tra").write_text("2 2\n0 1 1\n1 one 1\n")
    out = _run(tmp_path / "bad.tra", "Pmax=? [F<=1 true]")
    assert out.returncode == 2 and "bad.tra, line 3: target state 'one'" in out.stderr
    assert "Traceback" not in out.stderr
