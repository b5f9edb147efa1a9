"""CTMDP model value and MODEL.json validation: derived rates and one clear error per problem."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError, markov_automaton_drn
from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import exit_code


def _model_json(**over):
    data = {
        "states": 3,
        "initial": 0,
        "labels": {"goal": [2], "bad": [1]},
        "transitions": [
            {"from": 0, "action": "fast", "to": 2, "rate": 1.0},
            {"from": 0, "action": "fast", "to": 1, "rate": 1.0},
            {"from": 0, "action": "slow", "to": 2, "rate": 0.5},
            {"from": 0, "action": "slow", "to": 0, "rate": 1.5},
            {"from": 1, "action": "stay", "to": 1, "rate": 1.0},
            {"from": 2, "action": "stay", "to": 2, "rate": 1.0},
        ],
    }
    data.update(over)
    return data


def test_derived_rates_probabilities_and_pairs():
    m = CTMDP.from_json(_model_json())
    assert m.n_states == 3 and m.n_pairs == 4 and m.actions == ("fast", "slow", "stay")
    assert [m.pair_name(k) for k in range(4)] == ["fast", "slow", "stay", "stay"]
    assert m.pair_state.tolist() == [0, 0, 1, 2]
    assert np.allclose(m.exit_rates, [2.0, 2.0, 1.0, 1.0])
    p = m.probabilities.toarray()
    assert np.allclose(p[0], [0, 0.5, 0.5]) and np.allclose(p[1], [0.75, 0, 0.25])
    assert m.nonuniform_state() is None
    assert np.allclose(m.state_exit_rates(method="discretise"), [2, 1, 1])
    assert m.label("goal").tolist() == [False, False, True]
    # the JSON round trip keeps the model
    again = CTMDP.from_json(json.loads(json.dumps(m.to_json())))
    assert (again.rates != m.rates).nnz == 0 and again.actions == m.actions


def test_arrays_are_read_only():
    m = CTMDP.from_json(_model_json())
    with pytest.raises(ValueError):
        m.pair_state[0] = 1
    with pytest.raises(ValueError):
        m.labels["goal"][0] = True


def _error(data) -> str:
    with pytest.raises(CTMDPError) as info:
        CTMDP.from_json(data, source="M.json")
    assert isinstance(info.value, TlswarmError) and exit_code(info.value) == 2
    return str(info.value)


def test_negative_and_zero_rates_name_the_transition():
    data = _model_json()
    data["transitions"][2]["rate"] = -0.5
    msg = _error(data)
    assert "M.json" in msg and "transitions[2]" in msg and "-0.5" in msg and "positive" in msg
    data["transitions"][2]["rate"] = 0
    assert "transitions[2]" in _error(data)
    data["transitions"][2]["rate"] = "fast"
    assert "transitions[2]" in _error(data)


def test_blocking_state_is_named():
    data = _model_json()
    data["transitions"] = [t for t in data["transitions"] if t["from"] != 1]
    msg = _error(data)
    assert "state 1" in msg and "blocking" in msg and "self-loop" in msg


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"states": 0}, "'states'"),
        ({"initial": 7}, "'initial'"),
        ({"labels": {"goal": [5]}}, "labels['goal']"),
        ({"labels": {"goal": "2"}}, "labels['goal']"),
        ({"colour": 1}, "unknown key 'colour'"),
        ({"transitions": {"a": 1}}, "'transitions' must be a list"),
    ],
)
def test_structural_errors(change, fragment):
    assert fragment in _error(_model_json(**change))


def test_transition_shape_errors():
    data = _model_json()
    data["transitions"][1] = {"from": 0, "action": "fast", "to": 1}
    assert "transitions[1] misses 'rate'" in _error(data)
    data = _model_json()
    data["transitions"][1]["to"] = 9
    assert "transitions[1]" in _error(data) and "'to' = 9" in _error(data)
    data = _model_json()
    data["transitions"].append(dict(data["transitions"][0]))
    assert "repeats transitions[0]" in _error(data)
    assert "top level" in _error([1, 2])
    assert "missing key 'states'" in _error({"transitions": []})


def test_non_locally_uniform_state_is_named_where_the_method_needs_it():
    data = _model_json()
    data["transitions"][3]["rate"] = 1.0  # slow now exits at 1.5, fast at 2
    m = CTMDP.from_json(data)
    assert m.nonuniform_state() == 0
    with pytest.raises(CTMDPError) as info:
        m.state_exit_rates(method="discretise")
    msg = str(info.value)
    assert "state 0" in msg and "fast: 2" in msg and "slow: 1.5" in msg and "'unif'" in msg


def test_load_reports_bad_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"states": 2,\n "initial": }')
    with pytest.raises(CTMDPError, match=r"line 2, column 13"):
        CTMDP.load(bad)
    with pytest.raises(CTMDPError, match="cannot read"):
        CTMDP.load(tmp_path / "missing.json")
    with pytest.raises(CTMDPError, match="unknown label 'nope'"):
        CTMDP.from_json(_model_json()).label("nope")


def test_markov_automaton_export_counts_states_and_choices():
    m = CTMDP.from_json(_model_json())
    lab = {"goal": m.label("goal")}
    late = markov_automaton_drn(m, lab).splitlines()
    assert late[late.index("@nr_states") + 1] == "6" and late[late.index("@nr_choices") + 1] == "7"
    assert "state 0 !2.0 init" in late and "state 5 !0 goal" in late
    early = markov_automaton_drn(m, lab, late=False).splitlines()
    assert early[early.index("@nr_states") + 1] == "7"
    assert "state 0 !0 init" in early and "state 6 !1.0 goal" in early
