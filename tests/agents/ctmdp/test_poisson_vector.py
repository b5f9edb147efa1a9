"""The in-place blocked Poisson sum equals the plain one (any size, block edges included)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from tlswarm.agents.ctmdp import unif_bounds as ub
from tlswarm.agents.ctmdp.sparse import Csr


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 40),
    lam=st.floats(0.0, 600.0),
    value=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_blocked_sum_equals_the_plain_sum(n, lam, value, seed):
    rng = np.random.default_rng(seed)
    a = sp.random(n, n, density=0.3, random_state=seed, format="csr")
    a = sp.csr_matrix(a / max(1.0, float(a.sum(axis=1).max())))  # substochastic rows
    pol = ub.PolicyRows(jump=Csr(a), jump_goal=rng.random(n) * 0.01)
    w = rng.random(n)
    weights, _ = ub.poisson_weights(lam, 1e-12)
    ref = ub.poisson_sum(w, lambda u: pol.step(u, value), weights)
    got = ub._poisson_vector(pol, w, weights, value)
    assert np.allclose(got, ref, rtol=1e-13, atol=1e-15)


def test_block_edges():
    # exactly one, two and a part of a block of terms
    n = 7
    a = sp.csr_matrix(np.full((n, n), 0.1))
    pol = ub.PolicyRows(jump=Csr(a), jump_goal=np.full(n, 0.05))
    w = np.linspace(0.0, 1.0, n)
    for size in (1, 2, ub.BLOCK - 1, ub.BLOCK, ub.BLOCK + 1, 2 * ub.BLOCK - 1, 3 * ub.BLOCK):
        weights = np.full(size, 1.0 / size)
        ref = ub.poisson_sum(w, lambda u: pol.step(u, True), weights)
        assert np.allclose(ub._poisson_vector(pol, w, weights, True), ref, rtol=1e-14), size


def test_large_lambda_weights_match_exact_decimal_values():
    # ln w_k = k ln lam - lam - ln k! in 50-digit decimals, at and around the mode
    from decimal import Decimal, getcontext

    getcontext().prec = 50
    for lam in (400.0, 2015.0, 20000.0):
        w, tail = ub.poisson_weights(lam, 1e-12)
        assert abs(1.0 - float(np.sum(w)) - tail) < 1e-14
        for k in (int(lam) - 3 * int(lam**0.5), int(lam), int(lam) + 4 * int(lam**0.5)):
            ln_fact = sum(Decimal(j).ln() for j in range(1, k + 1))
            exact = (Decimal(k) * Decimal(lam).ln() - Decimal(lam) - ln_fact).exp()
            assert abs(Decimal(float(w[k])) - exact) / exact < Decimal("1e-12"), (lam, k)
