"""The direct-kernel CSR wrapper against scipy's own operators."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from tlswarm.agents.ctmdp.sparse import Csr


def test_products_rows_and_transposed_products_equal_scipys():
    rng = np.random.default_rng(1)
    for _ in range(50):
        shape = (int(rng.integers(1, 30)), int(rng.integers(1, 30)))
        a = sp.random(*shape, density=0.3, random_state=int(rng.integers(1e6)), format="csr")
        c = Csr(a)
        y, z = rng.random(shape[1]), rng.random(shape[0])
        assert np.allclose(c @ y, a @ y)
        assert np.allclose(c.rmatvec(z), a.T @ z)
        block = rng.random((shape[1], 2))
        assert np.allclose(c @ block, a @ block)
        assert np.allclose(c @ np.asfortranarray(block), a @ block)
        idx = rng.integers(0, shape[0], size=5)
        assert np.allclose(c.rows(idx) @ y, a[idx] @ y)


def test_a_large_block_goes_column_by_column():
    """Above MULTI_LIMIT entries each column is its own product; same result."""
    a = sp.random(300, 300, density=0.3, random_state=3, format="csr")
    block = np.random.default_rng(2).random((300, 3))
    assert a.nnz > 20_000
    assert np.allclose(Csr(a) @ block, a @ block)
