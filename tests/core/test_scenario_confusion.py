"""``[sensing] confusion`` (issue 16 part 3): rows = true class, columns = observed; every kind of
bad table is one located message (here, and through ``tlswarm run`` as a user meets it)."""

from __future__ import annotations

import pytest

from tests.cli import tlswarm
from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.scenario import CONFUSION_TOLERANCE, NONE_CLASS, Confusion, ScenarioError

HEAD = '''[run]
name = "conf"
seed = 3
[world]
map = """
#######
#a.b..#
#..c..#
#######
"""
known = "all"
[labels]
a = "alpha"
b = "beta"
c = "gamma"
z = "zeta"
[[robot]]
start = [1, 2]
task = "F alpha"
'''
INLINE = """[sensing]
range = 2
[sensing.confusion]
alpha = { alpha = 0.8, none = 0.2 }
beta = { beta = 0.7, alpha = 0.1, none = 0.2 }
none = { none = 0.9, alpha = 0.05, beta = 0.05 }
"""
TABLES = """[sensing]
range = 2
[sensing.confusion.alpha]
alpha = 0.8
none = 0.2
[sensing.confusion.none]
none = 1.0
"""


def test_inline_rows_and_sub_tables_give_the_matrix() -> None:
    s = parse_scenario(HEAD + INLINE)
    c = s.sensing.confusion
    assert c is not None and c.classes == ("alpha", "beta", NONE_CLASS)
    assert c.matrix == ((0.8, 0.0, 0.2), (0.1, 0.7, 0.2), (0.05, 0.05, 0.9))  # missing = 0
    assert c.class_of(frozenset({"gamma"})) == NONE_CLASS  # gamma is no class: read exactly
    t = parse_scenario(HEAD + TABLES).sensing.confusion
    assert t is not None and t.classes == ("alpha", NONE_CLASS)
    assert t.matrix == ((0.8, 0.2), (0.0, 1.0))
    assert parse_scenario(HEAD).sensing.confusion is None  # today's scenarios: no table


def test_the_two_class_table_is_the_bits() -> None:
    c = Confusion.two_class("alpha", 0.1, 0.25)
    assert c.classes == ("alpha", NONE_CLASS)
    assert c.p("alpha", "none") == 0.25 and c.p("none", "alpha") == 0.1
    assert c.draw_order("none") == ((0, 1), (0.1, 1.0))  # reported iff u < fp
    assert c.draw_order("alpha") == ((1, 0), (0.25, 1.0))  # reported iff u >= fn
    assert Confusion(classes=("alpha", "none"), matrix=((1, 0), (0, 1))).exact and not c.exact


def test_a_row_within_the_tolerance_is_accepted() -> None:
    eps = CONFUSION_TOLERANCE / 2
    text = HEAD + f"[sensing.confusion]\nalpha = {{ alpha = {0.8 + eps!r}, none = 0.2 }}\n"
    text += "none = { none = 1.0 }\n"
    assert parse_scenario(text).sensing.confusion is not None


# (table text, the line it must name, the key, a phrase of the message)
BAD = [
    (
        "[sensing.confusion]\nalpha = { alpha = 0.8, none = 0.15 }\nnone = { none = 1.0 }\n",
        "alpha = {",
        "[sensing.confusion] alpha",
        "row 'alpha' sums to 0.95",
    ),
    (
        "[sensing.confusion]\nzeta = { zeta = 1.0 }\nnone = { none = 1.0 }\n",
        "zeta = {",
        "[sensing.confusion] zeta",
        "class 'zeta' has no region",
    ),
    (
        "[sensing.confusion]\nomega = { omega = 1.0 }\nnone = { none = 1.0 }\n",
        "omega = {",
        "[sensing.confusion] omega",
        "unknown class 'omega'",
    ),
    (
        "[sensing.confusion]\nalpha = { alpha = 1.2, none = -0.2 }\nnone = { none = 1.0 }\n",
        "alpha = {",
        "[sensing.confusion] alpha.alpha",
        "is not a probability",
    ),
    (
        "[sensing.confusion.alpha]\nalpha = 1.1\nnone = -0.1\n[sensing.confusion.none]\nnone = 1\n",
        "alpha = 1.1",
        "[sensing.confusion.alpha] alpha",
        "is not a probability",
    ),
    (
        "[sensing.confusion.alpha]\nnone = -0.1\nalpha = 1.1\n[sensing.confusion.none]\nnone = 1\n",
        "none = -0.1",
        "[sensing.confusion.alpha] none",
        "entry -0.1 is negative",
    ),
    (
        "[sensing.confusion]\nalpha = { alpha = 1.0 }\n",
        "[sensing.confusion]",
        "[sensing.confusion]",
        'missing row "none"',
    ),
    (
        "[sensing.confusion]\nalpha = { alpha = 0.9, beta = 0.1 }\nnone = { none = 1.0 }\n",
        "alpha = {",
        "[sensing.confusion] alpha.beta",
        "observed class 'beta' has no row",
    ),
    (
        "[sensing]\nfalse_positive = 0.1\n[sensing.confusion]\nnone = { none = 1.0 }\n",
        "[sensing]",
        "[sensing] confusion",
        "beside a confusion table",
    ),
    (
        "[task]\nhorizon = -3\n",
        "horizon = -3",
        "[task] horizon",
        "integer >= 0",
    ),
]


def _line(text: str, start: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), 1) if ln.startswith(start))


@pytest.mark.parametrize(("table", "start", "key", "phrase"), BAD, ids=[b[3] for b in BAD])
def test_bad_tables_are_one_located_message(table: str, start: str, key: str, phrase: str):
    text = HEAD + table
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, source="c.toml")
    message = str(info.value)
    assert message.startswith(f"c.toml:{_line(text, start)}: {key}: "), message
    assert phrase in message and "expected" in message, message
    assert "\n" not in message


def test_one_class_per_cell() -> None:
    text = HEAD + INLINE.replace("none = {", "gamma = { gamma = 1.0 }\nnone = {")
    assert parse_scenario(text).sensing.confusion is not None
    # An uncertain region must be a class, and its candidates hold no other class.
    region = "[uncertain.alpha]\ncandidates = [[1, 1], [1, 3]]\nprior = [0.5, 0.5]\n"
    with pytest.raises(ScenarioError, match=r"\[uncertain.alpha\] candidates: candidate \[1, 3\]"):
        parse_scenario(HEAD + INLINE + region, source="c.toml")
    gamma = "[uncertain.gamma]\ncandidates = [[2, 3], [2, 4]]\nprior = [0.5, 0.5]\n"
    with pytest.raises(ScenarioError, match=r"\[uncertain.gamma\]: an uncertain region that is no"):
        parse_scenario(HEAD + INLINE + gamma, source="c.toml")


@pytest.mark.parametrize(("table", "start", "key", "phrase"), [BAD[0], BAD[1], BAD[5], BAD[9]])
def test_tlswarm_run_refuses_them_with_exit_2(tmp_path, table, start, key, phrase) -> None:
    path = tmp_path / "bad.toml"
    text = HEAD + table
    path.write_text(text)
    got = tlswarm("run", str(path), "--out", str(tmp_path / "runs"), timeout=60)
    assert got.returncode == 2, got.stderr
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in got.stderr, got.stderr
    assert f"{path}:{_line(text, start)}: {key}: " in lines[0] and phrase in lines[0], lines[0]
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
