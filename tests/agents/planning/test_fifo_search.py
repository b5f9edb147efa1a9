"""The planner's Python FIFO search gives scipy's breadth-first order and predecessors exactly."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import breadth_first_order

from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.planning import product
from tlswarm.agents.planning.product import ProductPlanner, fifo_search
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.core.grid import Grid


@st.composite
def graphs(draw: st.DrawFn) -> tuple[sp.csr_matrix, int]:
    """Random directed graphs in CSR with rows in arbitrary (not sorted) successor order."""
    n = draw(st.integers(1, 40))
    rows = [draw(st.lists(st.integers(0, n - 1), max_size=6, unique=True)) for _ in range(n)]
    indptr = np.cumsum([0] + [len(r) for r in rows]).astype(np.int32)
    indices = np.array([v for r in rows for v in r], dtype=np.int32)
    data = np.ones(indices.size)
    return sp.csr_matrix((data, indices, indptr), shape=(n, n)), draw(st.integers(0, n - 1))


@settings(max_examples=300, deadline=None)
@given(graphs())
def test_order_and_parents_equal_scipys(case: tuple[sp.csr_matrix, int]) -> None:
    same_as_scipy(case)


def same_as_scipy(case: tuple[sp.csr_matrix, int]) -> None:
    matrix, src = case
    want_order, want_pred = breadth_first_order(
        matrix, src, directed=True, return_predecessors=True
    )
    found = fifo_search(matrix.indptr, matrix.indices, src, matrix.shape[0])
    assert found is not None
    order, pred = found
    assert order.tolist() == want_order.tolist()
    assert pred.tolist() == np.where(want_pred < 0, -1, want_pred).tolist()


def test_a_search_past_its_limit_gives_up() -> None:
    chain = sp.csr_matrix((np.ones(9), np.arange(1, 10), np.r_[np.arange(10), 9]), shape=(10, 10))
    assert fifo_search(chain.indptr, chain.indices, 0, 9) is None
    found = fifo_search(chain.indptr, chain.indices, 0, 10)
    assert found is not None and found[0].tolist() == list(range(10))


MAP = """
#########
#a..#..b#
#.#.#.#.#
#...c...#
#########
"""


@pytest.mark.parametrize("task", ["F (a & F b)", "F c & F b & F a", "!c U b"])
def test_plans_are_the_same_when_the_search_is_handed_to_scipy(
    task: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    ts = TransitionSystem.from_grid(Grid.parse(MAP.strip("\n")))
    dfa = to_dfa(task)
    small = ProductPlanner(ts, dfa)
    in_python = [small.plan(cell) for cell in [(1, 1), (3, 4), (1, 7)]]
    reach_python = small.reach((1, 1), small.initial_dfa_state((1, 1)))
    assert not small._big
    monkeypatch.setattr(product, "PYTHON_BFS_NODES", 3)
    big = ProductPlanner(ts, dfa)
    in_c = [big.plan(cell) for cell in [(1, 1), (3, 4), (1, 7)]]
    reach_c = big.reach((1, 1), big.initial_dfa_state((1, 1)))
    assert big._big
    assert in_python == in_c
    assert reach_python.dist.tolist() == reach_c.dist.tolist()
    assert reach_python.parent.tolist() == reach_c.parent.tolist()


@st.composite
def wide_graphs(draw: st.DrawFn) -> tuple[sp.csr_matrix, int]:
    """Graphs whose queue gets wide enough for the search's numpy steps."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2_100, 6_000))
    degree = rng.integers(0, 5, size=n)
    degree[0] = 4
    indptr = np.r_[0, np.cumsum(degree)].astype(np.int32)
    indices = rng.integers(0, n, size=int(degree.sum())).astype(np.int32)
    # Duplicate successors in a row are legal in CSR and must keep the first-occurrence rule.
    return sp.csr_matrix((np.ones(indices.size), indices, indptr), shape=(n, n)), 0


@settings(max_examples=40, deadline=None)
@given(wide_graphs())
def test_the_numpy_phase_keeps_scipys_order_and_parents(case: tuple[sp.csr_matrix, int]) -> None:
    same_as_scipy(case)


def test_a_robot_process_searches_big_products_without_scipy(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(product, "PYTHON_BFS_NODES", 3)
    monkeypatch.setattr(product, "_WITHOUT_SCIPY_UP_TO", 0)
    product.avoid_scipy(10_000)
    ts = TransitionSystem.from_grid(Grid.parse(MAP.strip("\n")))
    planner = ProductPlanner(ts, to_dfa("F c & F b & F a"))
    planner.plan((1, 1))
    assert not planner._big and planner._product is None
