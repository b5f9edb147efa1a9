"""One scheduler class: X<=t and F<=t agree where they describe one event (closed forms)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tlswarm.agents.ctmdp.bounded import next_bounded, until_bounded
from tlswarm.agents.ctmdp.model import CTMDP
from tlswarm.agents.ctmdp.next_late import next_switching
from tlswarm.agents.ctmdp.synthesis import synthesize

TAU_MAX = math.log(4) / 3  # fast's value 2/3 (1 - e^{-3r}) reaches the crossing 1/2
TAU_MIN = math.log(2)  # slow's value 1 - e^{-r} reaches 1/2


def _one_step() -> CTMDP:
    """fast: rate 2 to goal, 1 to fail (E = 3); slow: rate 1 to goal (E = 1). Not locally
    uniform; every successor of s0 is absorbing, so X<=t goal and F<=t goal are one event."""
    trans = [
        (0, "fast", 1, 2.0),
        (0, "fast", 2, 1.0),
        (0, "slow", 1, 1.0),
        (1, "stay", 1, 1.0),
        (2, "stay", 2, 1.0),
    ]
    return CTMDP.from_transitions(
        n_states=3, initial=0, labels={"goal": [1], "fail": [2]}, transitions=trans
    )


def _max_closed(r: float) -> float:
    # v' = max(2 - 3v, 1 - v): fast until v = 1/2, then slow
    if r <= TAU_MAX:
        return 2 / 3 * -math.expm1(-3 * r)
    return 1 - 0.5 * math.exp(-(r - TAU_MAX))


def _min_closed(r: float) -> float:
    # v' = min(2 - 3v, 1 - v): slow until v = 1/2, then fast towards 2/3
    if r <= TAU_MIN:
        return -math.expm1(-r)
    return 2 / 3 - (2 / 3 - 0.5) * math.exp(-3 * (r - TAU_MIN))


@pytest.mark.parametrize("t", [0.3, TAU_MAX, 1.0, 3.0])
def test_next_and_eventually_agree_on_a_one_step_model_in_closed_form(t):
    m = _one_step()
    for query, closed in (("Pmax", _max_closed), ("Pmin", _min_closed)):
        x = synthesize(m, f"{query}=? [X<={t!r} goal]")
        f = synthesize(m, f"{query}=? [F<={t!r} goal]", epsilon=1e-9)
        assert x.value == pytest.approx(closed(t), abs=1e-13)
        assert f.value == pytest.approx(closed(t), abs=1e-9)
        assert x.scheduler == f.scheduler


def test_the_switch_is_in_the_policy_and_beats_the_early_scheduler():
    m = _one_step()
    r = synthesize(m, "Pmax=? [X<=2 goal]")
    pol = r.policy
    assert pol is not None and pol.kind == "piecewise"
    assert pol.breakpoints[1] == pytest.approx(TAU_MAX, abs=1e-14)
    assert pol.action(0, 0.1) == "fast" and pol.action(0, 1.0) == "slow"
    # eq. 3.1 fixes the action on entering s0: strictly less at t = 2
    early, _ = next_bounded(m, m.label("goal"), 2.0, maximise=True)
    assert early[0] == pytest.approx(max(2 / 3 * (1 - math.exp(-6)), 1 - math.exp(-2)))
    assert r.value - early[0] > 0.02  # 0.8926 against 0.8647
    assert r.value == pytest.approx(_max_closed(2.0), abs=1e-13)
    mn = synthesize(m, "Pmin=? [X<=2 goal]").policy
    assert mn is not None and mn.action(0, 0.5) == "slow" and mn.action(0, 1.0) == "fast"


def _random_model(draw, uniform: bool) -> tuple[CTMDP, np.ndarray]:
    n = draw(st.integers(2, 5))
    trans = []
    for s in range(n):
        for a in range(draw(st.integers(1, 3))):
            dests = draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=3, unique=True))
            w = [draw(st.floats(0.1, 3.0)) for _ in dests]
            scale = 2.0 / sum(w) if uniform else 1.0
            trans += [(s, f"a{a}", d, wi * scale) for d, wi in zip(dests, w, strict=True)]
    target = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    m = CTMDP.from_transitions(n_states=n, initial=0, labels={}, transitions=trans)
    return m, target


@st.composite
def _models(draw, uniform: bool = False):
    return _random_model(draw, uniform)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_models(), st.floats(0.05, 3.0), st.booleans())
def test_next_equals_eventually_on_the_one_step_unfolding(mt, t, maximise):
    # X<=t T in M is F<=t goal in M', where every jump of M lands in an absorbing goal (if
    # its destination is in T) or fail state: the same event, the same scheduler class.
    m, target = mt
    n = m.n_states
    trans = []
    for tr in m.transitions():
        trans.append((tr.src, tr.action, n if target[tr.dst] else n + 1, tr.rate))
    merged: dict[tuple[int, str, int], float] = {}
    for s, a, d, r in trans:
        merged[(s, a, d)] = merged.get((s, a, d), 0.0) + r
    one = [(s, a, d, r) for (s, a, d), r in merged.items()]
    one += [(n, "stay", n, 1.0), (n + 1, "stay", n + 1, 1.0)]
    m1 = CTMDP.from_transitions(n_states=n + 2, initial=0, labels={}, transitions=one)
    x = next_switching(m, target, t, maximise=maximise)
    goal = np.zeros(n + 2, dtype=bool)
    goal[n] = True
    f = until_bounded(m1, np.ones(n + 2, dtype=bool), goal, t, epsilon=1e-9, maximise=maximise)
    assert np.allclose(x.values, f.values[:n], atol=2e-9)
    # and the switching scheduler is never worse than eq. 3.1's early one
    early, _ = next_bounded(m, target, t, maximise=maximise)
    sign = 1.0 if maximise else -1.0
    assert np.all(sign * (x.values - early) >= -1e-15)


@settings(max_examples=25, deadline=None)
@given(_models(uniform=True), st.floats(0.05, 5.0), st.booleans())
def test_locally_uniform_models_keep_eq_3_1_bit_for_bit(mt, t, maximise):
    m, target = mt
    x = next_switching(m, target, t, maximise=maximise)
    early, choice = next_bounded(m, target, t, maximise=maximise)
    assert x.values.tolist() == early.tolist()
    assert len(x.decisions) == 1 and x.decisions[0].tolist() == choice.tolist()


def test_unbounded_next_is_the_jump_probability():
    m = _one_step()
    r = synthesize(m, "Pmax=? [X goal]")
    assert r.value == 1.0 and r.policy is not None and r.policy.action(0) == "slow"
    assert synthesize(m, "Pmin=? [X goal]").value == pytest.approx(2 / 3, abs=1e-15)
