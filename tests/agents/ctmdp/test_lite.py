"""The numpy-free path of `tlswarm csl` equals the numpy path wherever it answers, else declines."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from tlswarm.agents.ctmdp import bounded, unif
from tlswarm.agents.ctmdp.choices import _poisson_table
from tlswarm.agents.ctmdp.lite import (
    LITE_WORK,
    NO_CHOICE_TAIL,
    TINY_STEPS,
    lite_results,
    poisson_table,
    read_model,
    synthesize_lite,
)
from tlswarm.agents.ctmdp.model import CTMDP
from tlswarm.agents.ctmdp.poisson import POISSON_DIRECT
from tlswarm.agents.ctmdp.synthesis import synthesize
from tlswarm.coordinator.commands.csl import _human

ROOT = Path(__file__).resolve().parents[3]
LIT = ROOT / "benchmarks" / "ctmdp_models"


def test_constants_are_the_numpy_paths():
    from tlswarm.agents.logic import csl, parser

    assert csl.MAX_FORMULA_CHARS == parser.MAX_FORMULA_CHARS  # one limit, two readers
    assert NO_CHOICE_TAIL == unif.NO_CHOICE_TAIL
    assert TINY_STEPS == bounded.TINY_STEPS
    # the direct recurrence's range: just below it both use it, at it both switch
    for lam in (POISSON_DIRECT * (1 - 1e-9), POISSON_DIRECT):
        assert poisson_table(lam, 1e-9)[0] == _poisson_table(lam, 1e-9)[0].tolist()


@pytest.mark.parametrize("lam", [0.0, 1e-3, 0.5, 7.0, 30.0, 399.9, 400.0, 1234.5, 5000.0, 4e4])
@pytest.mark.parametrize("delta", [1e-3, 1e-9, 1e-13])
def test_poisson_weights_are_the_numpy_paths(lam, delta):
    mine, tail = poisson_table(lam, delta)
    ref, ref_tail = _poisson_table(lam, delta)
    assert len(mine) == ref.size
    if lam < POISSON_DIRECT:  # the same float operations: identical
        assert mine == ref.tolist() and tail == ref_tail
    else:  # math.log/exp against numpy's: within rounding
        assert max(abs(a - b) for a, b in zip(mine, ref.tolist(), strict=True)) <= 1e-15
        assert math.isclose(tail, ref_tail, rel_tol=1e-9, abs_tol=1e-18)


def _same(model_data: dict, formula: str, epsilon: float = 1e-6) -> bool:
    """Lite equals numpy (to rounding) where it answers; returns whether it answered."""
    lite = read_model(model_data)
    assert lite is not None
    mine = synthesize_lite(lite, formula, epsilon=epsilon)
    if mine is None:
        return False
    ref = synthesize(CTMDP.from_json(model_data), formula, epsilon=epsilon)
    a, b = mine.to_json(), ref.to_json()
    assert set(a) == set(b)
    for key in ("formula", "policy", "nested", "epsilon", "method", "scheduler"):
        assert a[key] == b[key], key
    assert math.isclose(a["error_bound"], b["error_bound"], rel_tol=1e-12, abs_tol=0.0)
    if isinstance(b["value"], bool):
        assert a["values"] == b["values"]
    else:
        assert max(abs(x - y) for x, y in zip(a["values"], b["values"], strict=True)) <= 1e-12
        # the printed answer too (10 digits of the value, 3 of the bound)
        assert _human(mine).splitlines()[2:] == _human(ref).splitlines()[2:]
    return True


@pytest.mark.parametrize("name", ["erlang-10-10", "philosophers-4", "tandem-5", "fms-3"])
def test_literature_ctmcs_equal_the_numpy_path(name):
    entry = next(e for e in json.loads((LIT / "index.json").read_text()) if e["name"] == name)
    data = json.loads((LIT / f"{name}.json").read_text())
    assert _same(data, entry["formula"])


def _chain(rates: list[float], *, loop: bool = True) -> dict:
    """A birth chain 0 -> 1 -> ... -> n with self-loops, one action per state, and a
    failure state n + 1 reached from every state."""
    n = len(rates)
    trans = []
    for s, r in enumerate(rates):
        trans.append({"from": s, "action": f"a{s % 3}", "to": s + 1, "rate": r})
        trans.append({"from": s, "action": f"a{s % 3}", "to": n + 1, "rate": 0.1 * r})
        if loop:
            trans.append({"from": s, "action": f"a{s % 3}", "to": s, "rate": 0.5})
    trans += [
        {"from": n, "action": "stay", "to": n, "rate": 1.0},
        {"from": n + 1, "action": "stay", "to": n + 1, "rate": 1.0},
    ]
    return {
        "states": n + 2,
        "initial": 0,
        "labels": {"goal": [n], "fail": [n + 1], "mid": list(range(1, n))},
        "transitions": trans,
    }


@pytest.mark.parametrize(
    "formula",
    [
        "Pmax=? [F<=2 goal]",
        "Pmin=? [F<=2 goal]",
        "Pmax=? [!fail U<=3.5 goal]",
        "Pmin=? [(mid | goal) U<=1 goal]",
        "Pmax=? [G<=1.5 !fail]",
        "Pmin=? [G<=0.25 (mid | !goal)]",
        "P>=0.2 [F<=2 goal]",
        "P<0.9 [!fail U<=2 goal]",
        "Pmax=? [F<=2 mid]",  # the initial state is undecided, others decided
        "Pmax=? [F<=2 !mid]",  # the initial state is the goal: a decided focus
    ],
)
def test_formulas_equal_the_numpy_path(formula):
    assert _same(_chain([1.0, 2.5, 0.7, 4.0]), formula)


@settings(max_examples=40, deadline=None)
@given(
    rates=st.lists(st.floats(0.05, 20.0), min_size=1, max_size=6),
    loop=st.booleans(),
    t=st.floats(0.01, 30.0),
    maximise=st.booleans(),
    epsilon=st.sampled_from([1e-3, 1e-6, 1e-9]),
)
def test_random_chains_equal_the_numpy_path(rates, loop, t, maximise, epsilon):
    opt = "max" if maximise else "min"
    assert _same(_chain(rates, loop=loop), f"P{opt}=? [!fail U<={t!r} goal]", epsilon)


@pytest.mark.parametrize(
    "formula",
    [
        "Pmax=? [F goal]",  # unbounded: the long-run solvers
        "Pmax=? [X<=1 goal]",  # next
        "Smax=? [goal]",
        "P>=0.5 [F<=1 P>=0.5 [F<=1 goal]]",  # nested operators
        "Pmax=? [F<=1 nolabel]",  # the numpy path names the unknown label
        "Pmax=? [F<=0 goal]",  # t = 0
        "Pmax=? [F<=1e-12 goal]",  # q t below TINY_STEPS * epsilon: the t = 0 answer
        "Pmax=? [F<=1e7 goal]",  # past the step limit: the limit's message
        "Pmax=? [F<=",  # a parse error
    ],
)
def test_other_formulas_are_declined(formula):
    lite = read_model(_chain([1.0, 2.0]))
    assert lite is not None
    assert synthesize_lite(lite, formula) is None


def test_choices_long_sums_and_bad_models_are_declined(tmp_path):
    seed = json.loads((ROOT / "examples" / "ctmdp" / "example_3_2.json").read_text())
    lite = read_model(seed)
    assert lite is not None and synthesize_lite(lite, "Pmax=? [F<=1 b]") is None  # a choice
    chain = read_model(_chain([50.0, 50.0]))
    assert chain is not None
    assert synthesize_lite(chain, f"Pmax=? [F<={LITE_WORK / 50:g} goal]") is None  # the work
    good = _chain([1.0, 2.0])
    bad = [
        [],
        {"states": 2},
        good | {"extra": 1},
        good | {"states": True},
        good | {"initial": 9},
        good | {"labels": {"g": [7]}},
        good | {"labels": {'a"b': [0]}},
        good | {"transitions": good["transitions"] + [good["transitions"][0]]},  # repeated
        good | {"transitions": good["transitions"][:-1]},  # a blocking state
        good | {"transitions": [dict(good["transitions"][0], rate=True)]},
        good | {"transitions": [dict(good["transitions"][0], rate=1e101)]},
        good | {"transitions": [dict(good["transitions"][0], rate=10**400)]},
        good | {"transitions": [dict(good["transitions"][0], action="")]},
        good | {"transitions": [dict(good["transitions"][0], to=-1)]},
    ]
    for data in bad:
        assert read_model(data) is None, data
    assert read_model(good, max_states=3) is None  # the limits of the full reader
    path = tmp_path / "m.json"
    path.write_text(json.dumps(good))
    assert lite_results(str(path), good, ["Pmax=? [F<=1 goal]"], epsilon=1e-6) is not None
    assert (
        lite_results(str(path), good, ["Pmax=? [F<=1 goal]"], epsilon=1e-6, max_transitions=1)
        is None
    )
    # one formula it declines sends them all to the numpy path
    assert (
        lite_results(str(path), good, ["Pmax=? [F<=1 goal]", "Pmax=? [F goal]"], epsilon=1e-6)
        is None
    )


CHILD = """  # heavy: numpy or the LTL parser was imported
import io, json, sys
from contextlib import redirect_stdout
from tlswarm.coordinator.cli import main
buf = io.StringIO()
with redirect_stdout(buf):
    code = main(["csl", *sys.argv[1:]])
heavy = ("numpy" in sys.modules) or ("tlswarm.agents.logic.parser" in sys.modules)
print(json.dumps([heavy, code, buf.getvalue()]))
"""


def _cli(*args: str) -> tuple[bool, int, str]:
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=True,
    )
    heavy, code, out = json.loads(done.stdout.strip().splitlines()[-1])
    return bool(heavy), int(code), str(out)


def test_the_cli_answers_small_ctmcs_without_numpy_and_the_same(tmp_path):
    model = tmp_path / "chain.json"
    data = _chain([1.0, 2.5, 0.7])
    model.write_text(json.dumps(data))
    ref = synthesize(CTMDP.from_json(data), "P>=0.3 [!fail U<=2 goal]")
    heavy, code, out = _cli(str(model), "P>=0.3 [!fail U<=2 goal]")
    assert not heavy
    assert code == (0 if ref.value else 1)
    assert out.strip() == _human(ref)
    heavy, code, out = _cli(str(model), "Pmax=? [F<=2 goal]", "--json")
    assert not heavy and code == 0
    ref_json = synthesize(CTMDP.from_json(data), "Pmax=? [F<=2 goal]").to_json()
    got = json.loads(out)
    assert got["policy"] == ref_json["policy"] and abs(got["value"] - ref_json["value"]) < 1e-12
    # a model with a choice takes the numpy path
    heavy, code, _ = _cli(str(ROOT / "examples" / "ctmdp" / "example_3_2.json"), "Pmax=? [F<=1 b]")
    assert heavy and code == 0


_json = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**400), 10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=4),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=20,
)
_entry = st.fixed_dictionaries(
    {
        "from": st.integers(-1, 3) | st.booleans() | st.floats(0, 3),
        "action": st.sampled_from(["a", "b", "", 1]),
        "to": st.integers(-1, 3),
        "rate": st.floats(allow_nan=True, allow_infinity=True) | st.integers(-2, 10**120),
    }
)


@st.composite
def _mutated_chain(draw: st.DrawFn) -> dict:
    """A valid chain (one action per state) with at most one field of one entry replaced."""
    data = _chain(draw(st.lists(st.floats(0.1, 5.0), min_size=1, max_size=4)))
    if draw(st.booleans()):
        trans = data["transitions"]
        i = draw(st.integers(0, len(trans) - 1))
        key = draw(st.sampled_from(["from", "action", "to", "rate"]))
        trans[i] = dict(trans[i], **{key: draw(_json)})
    return data


@settings(max_examples=250, deadline=None)
@given(
    data=_json
    | _mutated_chain()
    | st.fixed_dictionaries(
        {
            "states": st.integers(0, 4) | st.booleans(),
            "transitions": st.lists(_entry, max_size=8),
        },
        optional={
            "labels": st.dictionaries(
                st.sampled_from(["g", "", 'a"']), st.lists(st.integers(-1, 4)), max_size=2
            ),
            "initial": st.integers(-1, 4) | st.none(),
        },
    ),
    formula=st.sampled_from(
        [
            "Pmax=? [F<=1 goal]",
            "P>=0.5 [G<=2 !fail]",
            "Pmin=? [!fail U<=0.7 goal]",
            "Pmin=? [mid U<=1e-300 goal]",
            "Pmax=? [F<=1e300 goal]",
            "Pmax=? [F<=1 g]",
        ]
    )
    | st.text(max_size=20),
)
def test_any_input_is_answered_or_declined_never_raised(data, formula):
    """The lite path never raises: malformed models and formulas are the numpy path's to
    report; whatever it answers agrees with the numpy path."""
    model = read_model(data)
    event("model read" if model is not None else "model declined")
    if model is None:
        return
    res = synthesize_lite(model, formula)
    event("answered" if res is not None else "formula declined")
    if res is not None:
        assert _same(data, formula)


def test_a_specs_file_of_lite_formulas_is_answered_without_numpy(tmp_path):
    model = tmp_path / "chain.json"
    data = _chain([1.0, 0.4])
    model.write_text(json.dumps(data))
    specs = tmp_path / "specs.csl"
    specs.write_text("# two queries\nPmax=? [F<=1 goal]\n\nP>=0.99 [G<=0.5 !fail]\n")
    heavy, code, out = _cli(str(model), "--specs", str(specs), "--json")
    assert not heavy
    got = json.loads(out)["results"]
    assert [r["line"] for r in got] == [2, 4]
    for r, formula in zip(got, ["Pmax=? [F<=1 goal]", "P>=0.99 [G<=0.5 !fail]"], strict=True):
        ref = synthesize(CTMDP.from_json(data), formula)
        assert r["holds"] == (ref.value is not False) and r["policy"] == ref.to_json()["policy"]
    assert code == (0 if all(r["holds"] for r in got) else 1)
