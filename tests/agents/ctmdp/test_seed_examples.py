"""The seed's Examples 3.2-3.4 on examples/ctmdp/example_3_2.json: its vector, policies, steps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tlswarm.agents.ctmdp.bounded import discretisation_steps
from tlswarm.agents.ctmdp.model import CTMDP
from tlswarm.agents.ctmdp.synthesis import synthesize

EXAMPLE = Path(__file__).resolve().parents[3] / "examples" / "ctmdp" / "example_3_2.json"


@pytest.fixture(scope="module")
def model() -> CTMDP:
    return CTMDP.load(EXAMPLE)


def test_example_3_2_actions_exit_rates_and_local_uniformity(model):
    acts = [
        sorted(model.pair_name(k) for k in range(model.pair_ptr[s], model.pair_ptr[s + 1]))
        for s in range(4)
    ]
    assert acts == [["beta"], ["alpha", "beta"], ["alpha", "gamma"], ["gamma"]]
    assert model.nonuniform_state() is None
    e = model.state_exit_rates(method="discretise")
    assert e.tolist() == pytest.approx([1 / 4, 1 / 4, 1 / 2, 1 / 3], abs=1e-16)


def test_example_3_3_vector_and_policy(model):
    sat = ~(model.label("a") & model.label("b"))
    # the seed's Phi: 1 - e^{-E(s) t} where s satisfies !(a & b), else 0
    e = model.state_exit_rates(method="discretise")
    phi = np.where(sat, -np.expm1(-e * 4.0), 0.0)
    assert np.round(phi, 4).tolist() == [0.6321, 0.6321, 0.8647, 0.0]
    r = synthesize(model, "Pmax=? [X<=4 !(a & b)]")
    assert r.policy is not None and r.policy.kind == "stationary"
    assert r.policy.actions[0] == ("beta", "alpha", "gamma", "gamma")
    # eq. 3.1 exactly with our probabilities: P(s2, gamma, Sat) = 3/4
    exact = [1 - math.exp(-1), 1 - math.exp(-1), 0.75 * (1 - math.exp(-2)), 0.0]
    assert r.values.tolist() == pytest.approx(exact, abs=1e-15)


@pytest.mark.parametrize("method", ["unif", "discretise"])
def test_example_3_4_policy_beta_in_s0_and_s1(model, method):
    eps = 1e-7 if method == "unif" else 0.0625  # the seed's k = 50 steps of T = 0.1
    r = synthesize(model, "Pmax=? [F<=5 a]", epsilon=eps, method=method)
    pol = r.policy
    assert pol is not None
    assert {pol.actions[k][:2] for k in range(len(pol.actions))} == {("beta", "beta")}
    assert pol.actions[0][2:] == (None, None)  # s2, s3 are a-states
    # closed form: s0 -> s2 (goal) w.p. 2/3 after Exp(1/4); else via s1 and beta, Erlang(2)
    x = 5 / 4
    exact = 2 / 3 * (1 - math.exp(-x)) + 1 / 3 * (1 - math.exp(-x) * (1 + x))
    if method == "unif":
        assert abs(r.value - exact) <= 1e-7
    else:
        assert discretisation_steps(model, 5.0, eps) == 50
        assert exact - 0.0625 <= r.value <= exact  # eq. 3.4 is a lower bound


def test_example_3_4_e_reads_one_half(model):
    # "E_C(s) = 12" is E = 1/2 (the largest exit rate): epsilon 0.1 gives k = 32 by the bound
    assert model.max_exit_rate == 0.5
    assert discretisation_steps(model, 5.0, 0.1) == 32
