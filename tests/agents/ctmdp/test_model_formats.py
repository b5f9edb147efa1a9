"""Storm DRN and PRISM explicit files: the same model and values as MODEL.json; bad lines named."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from tlswarm.agents.ctmdp.drn import ModelFormatError, read_drn
from tlswarm.agents.ctmdp.load import load_model
from tlswarm.agents.ctmdp.model import CTMDP
from tlswarm.agents.ctmdp.synthesis import synthesize
from tlswarm.core.errors import TlswarmError

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = ROOT / "examples" / "ctmdp"

if os.environ.get("CI") == "true":  # CI installs stormpy: a missing import must fail there
    import stormpy
    import stormpy.io as storm_io
else:
    stormpy = pytest.importorskip("stormpy")
    storm_io = pytest.importorskip("stormpy.io")

# A Markov automaton: s1 and s4 are immediate (choices a/b, c/d), the rest Markovian; the
# probabilities are dyadic so Storm's 10-digit export is exact.
MA_PRISM = """ma
module m
  s : [0..5] init 0;
  <> s=0 -> 2.0:(s'=1);
  [a] s=1 -> 0.5:(s'=2) + 0.5:(s'=3);
  [b] s=1 -> 1:(s'=3);
  <> s=2 -> 3.0:(s'=4) + 1.0:(s'=5);
  <> s=3 -> 1.0:(s'=0) + 1.0:(s'=2);
  [c] s=4 -> 1:(s'=5);
  [d] s=4 -> 0.25:(s'=0) + 0.75:(s'=5);
  <> s=5 -> 1.0:(s'=5);
endmodule
label "goal" = s=5;
label "mid" = s=2;
"""

# The same model as a CTMDP by hand: Markovian states 0, 2, 3, 5 become 0, 1, 2, 3; a jump
# of s0 lands in s1 whose choice is made at the jump (late), so s0's actions are a and b; s2
# reaches s4 (choices c, d) with probability 3/4.
MA_AS_JSON = {
    "states": 4,
    "initial": 0,
    "labels": {"goal": [3], "mid": [1]},
    "transitions": [
        {"from": 0, "action": "a", "to": 1, "rate": 1.0},
        {"from": 0, "action": "a", "to": 2, "rate": 1.0},
        {"from": 0, "action": "b", "to": 2, "rate": 2.0},
        {"from": 1, "action": "c", "to": 3, "rate": 4.0},
        {"from": 1, "action": "d", "to": 0, "rate": 0.75},
        {"from": 1, "action": "d", "to": 3, "rate": 3.25},
        {"from": 2, "action": "__NOLABEL__", "to": 0, "rate": 1.0},
        {"from": 2, "action": "__NOLABEL__", "to": 1, "rate": 1.0},
        {"from": 3, "action": "__NOLABEL__", "to": 3, "rate": 1.0},
    ],
}

CTMC_PRISM = """ctmc
module m
  s : [0..2] init 0;
  <> s=0 -> 1.5:(s'=1) + 0.5:(s'=2);
  <> s=1 -> 2.0:(s'=2) + 0.25:(s'=0);
  <> s=2 -> 1.0:(s'=2);
endmodule
label "goal" = s=2;
"""


def _storm_drn(tmp_path: Path, text: str, name: str) -> tuple[Path, object]:
    src = tmp_path / f"{name}.prism"
    src.write_text(text)
    program = stormpy.parse_prism_program(str(src), prism_compatibility=True)
    options = stormpy.BuilderOptions()
    options.set_build_all_labels()
    options.set_build_choice_labels()
    model = stormpy.build_model(program, options=options)
    out = tmp_path / f"{name}.drn"
    storm_io.export_to_drn(model, str(out))
    return out, model


def test_storm_markov_automaton_reads_as_the_late_ctmdp(tmp_path):
    path, ma = _storm_drn(tmp_path, MA_PRISM, "ma")
    got = load_model(path)
    want = CTMDP.from_json(MA_AS_JSON)
    assert got.to_json() == want.to_json()
    for f in ("Pmax=? [F<=1.5 goal]", "Pmin=? [!mid U<=2 goal]", "Smax=? [mid]"):
        a = synthesize(got, f, epsilon=1e-8)
        b = synthesize(want, f, epsilon=1e-8)
        assert a.values.tolist() == b.values.tolist()
    # Storm's MA engine chooses in the immediate states on arrival - knowing the time, as
    # the late CTMDP's action does at the jump - so here its value is the same optimum.
    prop = stormpy.parse_properties('Pmax=? [F<=1.5 "goal"]')[0]
    env = stormpy.Environment()
    storm = stormpy.model_checking(ma, prop, environment=env).get_value(ma.initial_states[0])
    ours = synthesize(got, "Pmax=? [F<=1.5 goal]", epsilon=1e-8).value
    assert abs(storm - ours) < 1e-5


def test_storm_ctmc_reads_with_its_rates(tmp_path):
    path, ctmc = _storm_drn(tmp_path, CTMC_PRISM, "ctmc")
    got = load_model(path)
    rates = {(t.src, t.dst): t.rate for t in got.transitions()}
    assert rates == {(0, 1): 1.5, (0, 2): 0.5, (1, 2): 2.0, (1, 0): 0.25, (2, 2): 1.0}
    prop = stormpy.parse_properties('P=? [F<=0.7 "goal"]')[0]
    storm = stormpy.model_checking(ctmc, prop).get_value(ctmc.initial_states[0])
    ours = synthesize(got, "Pmax=? [F<=0.7 goal]", epsilon=1e-9).value
    assert abs(storm - ours) < 1e-6


def _write_explicit(model: CTMDP, stem: Path) -> Path:
    """PRISM's explicit layout, written independently of the reader."""
    tr = model.transitions()
    pairs = sorted({(t.src, t.action) for t in tr})
    index = {}
    for s, a in pairs:
        index[(s, a)] = sum(1 for q, _ in index if q == s)
    lines = [f"{model.n_states} {len(pairs)} {len(tr)}"]
    lines += [f"{t.src} {index[(t.src, t.action)]} {t.dst} {t.rate!r} {t.action}" for t in tr]
    stem.with_suffix(".tra").write_text("\n".join(lines) + "\n")
    names = ["init", *sorted(model.labels)]
    lab = [" ".join(f'{k}="{n}"' for k, n in enumerate(names))]
    for s in range(model.n_states):
        ks = [
            str(k)
            for k, n in enumerate(names)
            if (s == model.initial if k == 0 else model.labels[n][s])
        ]
        if ks:
            lab.append(f"{s}: {' '.join(ks)}")
    stem.with_suffix(".lab").write_text("\n".join(lab) + "\n")
    sta = ["(x)"] + [f"{s}:({s})" for s in range(model.n_states)]
    stem.with_suffix(".sta").write_text("\n".join(sta) + "\n")
    return stem.with_suffix(".tra")


@pytest.mark.parametrize("name", ["race", "grid_5x5", "example_3_2"])
def test_prism_explicit_round_trip_gives_equal_values(tmp_path, name):
    json_model = CTMDP.load(EXAMPLES / f"{name}.json")
    got = load_model(_write_explicit(json_model, tmp_path / name))
    assert got.to_json() == json_model.to_json()
    label = sorted(json_model.labels)[0]
    a = synthesize(got, f"Pmax=? [F<=2 {label}]")
    b = synthesize(json_model, f"Pmax=? [F<=2 {label}]")
    assert a.values.tolist() == b.values.tolist()


def test_ctmc_layout_of_prism_explicit(tmp_path):
    tra = tmp_path / "c.tra"
    tra.write_text("3 3\n0 1 2.5\n1 2 1\n2 2 1\n")
    (tmp_path / "c.lab").write_text('0="init" 1="goal"\n0: 0\n2: 1\n')
    m = load_model(tra)
    assert m.initial == 0 and m.labels["goal"].tolist() == [False, False, True]
    r = synthesize(m, "Pmax=? [F<=1 goal]", epsilon=1e-10)
    # hypoexponential(2.5, 1) distribution function at 1
    exact = 1 - (np.exp(-1.0) * 2.5 - np.exp(-2.5)) / 1.5
    assert abs(r.value - exact) < 1e-9


@pytest.mark.parametrize(
    ("files", "fragment"),
    [
        ({"m.tra": "2 1\n0 1\n"}, "m.tra, line 2: expected 'SRC DST RATE'"),
        ({"m.tra": "2 2\n0 1 1\n1 1 -3\n"}, "m.tra, line 3: rate '-3'"),
        ({"m.tra": "2 2\n0 5 1\n1 1 1\n"}, "m.tra, line 2: target state 5 is not in 0..1"),
        ({"m.tra": "2 3\n0 1 1\n1 1 1\n"}, "m.tra, line 1: header says 3 transitions"),
        ({"m.tra": "2 1 2\n0 0 1 1 a\n0 0 1 2 a\n"}, "m.tra, line 3: repeats line 2"),
        ({"m.tra": "2 2 3\n0 0 1 1 a\n0 0 0 1 b\n1 0 1 1 a\n"}, "line 3: choice 0 of state 0"),
        ({"m.tra": "x y\n"}, "m.tra, line 1: header field 'x'"),
        ({"m.tra": "2 2\n0 1 1\n1 1 1\n", "m.lab": "0=init\n"}, "m.lab, line 1"),
        ({"m.tra": "2 2\n0 1 1\n1 1 1\n", "m.lab": '0="init"\n7: 0\n'}, "m.lab, line 2: state 7"),
        ({"m.tra": "2 2\n0 1 1\n1 1 1\n", "m.sta": "(x)\n0:(0)\n2:(1)\n"}, "m.sta, line 3"),
        ({"m.tra": "2 2\n0 1 1\n0 0 1\n"}, "state 1 has no outgoing transition"),
    ],
)
def test_malformed_prism_explicit_files_name_the_line(tmp_path, files, fragment):
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(TlswarmError) as info:
        load_model(tmp_path / "m.tra")
    assert fragment in str(info.value)


DRN_OK = """@type: CTMC
@parameters

@reward_models

@nr_states
2
@model
state 0 !1 init
\taction __NOLABEL__
\t\t1 : 1
state 1 !1 goal
\taction __NOLABEL__
\t\t1 : 1
"""


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (DRN_OK.replace("@type: CTMC", "@type: MDP"), "line 1: @type 'MDP' is not continuous"),
        (
            DRN_OK.replace("\t\t1 : 1\nstate 1", "\t\t1 : x\nstate 1"),
            "line 11: 'x' is not a number",
        ),
        (DRN_OK.replace("\t\t1 : 1\nstate 1", "\t\t1 1\nstate 1"), "line 11: expected 'TARGET"),
        (DRN_OK.replace("state 1 !1", "state 3 !1"), "line 12: state 3 out of order"),
        (DRN_OK.replace("@nr_states\n2", "@nr_states\n5"), "line 7: @nr_states 5 but 2"),
        (DRN_OK.replace("\t\t1 : 1\nstate 1", "\t\t9 : 1\nstate 1"), "state 0 goes to 9"),
        (DRN_OK.replace("@model\n", "@model\n\t\t1 : 1\n"), "line 9: expected 'state"),
        (DRN_OK.replace("@parameters\n", "@parameters\np q\n"), "parametric models"),
        (DRN_OK.replace("@reward_models\n", "@oops\n"), "line 4: unknown section '@oops'"),
    ],
)
def test_malformed_drn_names_the_line(text, fragment):
    with pytest.raises(ModelFormatError) as info:
        read_drn(text, source="m.drn")
    assert fragment in str(info.value) and str(info.value).startswith("m.drn")


def test_drn_immediate_states_that_cannot_be_eliminated_are_refused():
    cyc = """@type: Markov Automaton
@model
state 0 !1 init
\taction x
\t\t1 : 1
state 1
\taction a
\t\t2 : 1
state 2
\taction b
\t\t1 : 1
"""
    with pytest.raises(ModelFormatError, match="line 6: immediate state 1 lies on a cycle"):
        read_drn(cyc, source="m.drn")
    labelled = """@type: Markov Automaton
@model
state 0 !1 init
\taction x
\t\t1 : 1
state 1 goal
\taction a
\t\t0 : 1
\taction b
\t\t2 : 1
state 2 !1
\taction x
\t\t2 : 1
"""
    with pytest.raises(ModelFormatError, match="line 6: immediate state 1 carries labels"):
        read_drn(labelled, source="m.drn")


def test_unknown_extension_is_refused(tmp_path):
    p = tmp_path / "model.xml"
    p.write_text("<x/>")
    with pytest.raises(ModelFormatError, match=r"unknown model format '\.xml'"):
        load_model(p)
