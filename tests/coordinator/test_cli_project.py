"""`tlswarm project` end to end: a real subprocess, JSON shape, verdicts and exit codes."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def tlswarm(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm.coordinator", "project", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )


def project_json(formula: str, *alphabets: str) -> dict:
    args = [formula]
    for a in alphabets:
        args += ["--alphabet", a]
    done = tlswarm(*args, "--json")
    out = json.loads(done.stdout)
    # README: exit 0 when trace-closed, 1 when not (a well-formed "no"), never another code
    assert done.returncode == (0 if out["trace_closed"] else 1), done.stderr
    return out


def accepts(local: dict, word) -> bool:
    """Run a local DFA given in the JSON shape."""
    table = {(t["from"], t["event"]): t["to"] for t in local["transitions"]}
    q = local["initial"]
    for e in word:
        q = table[(q, e)]
    return q in local["accepting"]


def test_json_shape_product_task():
    # F a & F b, Σ1 = {a}, Σ2 = {b}: each robot serves its event once.
    out = project_json("F a & F b", "r1=a", "r2=b")
    assert set(out) == {
        "events",
        "trace_closed",
        "trace_counterexample",
        "product_language",
        "product_counterexample",
        "local",
    }
    assert out["events"] == ["a", "b"]
    assert out["trace_closed"] is True and out["trace_counterexample"] is None
    assert out["product_language"] is True and out["product_counterexample"] is None
    assert list(out["local"]) == ["r1", "r2"]
    for name, e in (("r1", "a"), ("r2", "b")):
        local = out["local"][name]
        assert set(local) == {"events", "states", "initial", "accepting", "transitions"}
        assert local["events"] == [e]
        assert (local["states"], local["initial"], local["accepting"]) == (2, 0, [1])
        # Complete: one transition per state and event.
        assert len(local["transitions"]) == local["states"] * len(local["events"])
        assert not accepts(local, []) and accepts(local, [e]) and accepts(local, [e, e])


def test_json_not_trace_closed():
    # F (a & F b): "a b" is good, the trace-equivalent "b a" is not.
    out = project_json("F (a & F b)", "r1=a", "r2=b")
    assert out["trace_closed"] is False
    assert out["trace_counterexample"] == {
        "prefix": [],
        "pair": ["a", "b"],
        "suffix": [],
        "accepted": ["a", "b"],
        "rejected": ["b", "a"],
    }
    assert out["product_language"] is False
    assert out["product_counterexample"] == ["b", "a"]


def test_json_trace_closed_but_not_product():
    # F a | F b: both robots may leave it to the other; the empty word fools the product.
    out = project_json("F a | F b", "r1=a", "r2=b")
    assert out["trace_closed"] is True
    assert out["product_language"] is False
    assert out["product_counterexample"] == []
    assert all(accepts(out["local"][n], []) for n in ("r1", "r2"))


def test_json_shared_event_local_languages():
    # F (a & F c) & F (b & F c) with c shared: r1 needs a then c, r2 needs b then c.
    out = project_json("F (a & F c) & F (b & F c)", "r1=a,c", "r2=c,b")
    assert out["trace_closed"] and out["product_language"]
    r1, r2 = out["local"]["r1"], out["local"]["r2"]
    assert r2["events"] == ["b", "c"]
    for word in itertools.chain.from_iterable(itertools.product("ac", repeat=n) for n in range(5)):
        # Brute force: some a strictly before some c.
        want = any(x == "a" and "c" in word[i + 1 :] for i, x in enumerate(word))
        assert accepts(r1, word) == want, word
    assert accepts(r2, ["b", "c"]) and not accepts(r2, ["c", "b"])


def test_human_text():
    done = tlswarm("F (a & F b)", "--alphabet", "r1=a", "--alphabet", "r2=b")
    assert done.returncode == 1, done.stderr  # not trace-closed
    assert "trace-closed: no" in done.stdout
    assert '"a b"' in done.stdout and '"b a"' in done.stdout
    assert "local DFA of r1 over {a}: 2 states" in done.stdout
    ok = tlswarm("F a & F b", "--alphabet", "r1=a", "--alphabet", "r2=b")
    assert "trace-closed: yes" in ok.stdout and "product language: yes" in ok.stdout


def test_extra_known_proposition():
    out = tlswarm("F a", "--alphabet", "r1=a,z", "--propositions", "z", "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["events"] == ["a", "z"]


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["F (a", "--alphabet", "r1=a"], "column 3"),
        (["F a & G b", "--alphabet", "r1=a,b"], "column"),
        (["F a", "--alphabet", "r1"], "expected NAME=EVENT"),
        (["F a", "--alphabet", "=a"], "expected NAME=EVENT"),
        (["F a", "--alphabet", "r1=a,,b"], "empty event name"),
        (["F a", "--alphabet", "r1=a", "--alphabet", "r1=a"], "given twice"),
        (["F a", "--alphabet", "r-1=a"], "'r-1' is not a name"),
        (["F a", "--alphabet", "r1=a,z"], "'z', which is not a proposition"),
        (["F a & F b", "--alphabet", "r1=a"], "'b' is in no agent's alphabet"),
        (["F a"], "--alphabet"),
    ],
)
def test_bad_input_exits_2(args, fragment):
    done = tlswarm(*args)
    assert done.returncode == 2, (done.stdout, done.stderr)
    assert fragment in done.stderr
    assert "Traceback" not in done.stderr
    assert done.stdout == ""
