"""Transition systems from grids and networkx graphs: structure, labels, keys and validation."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest

from tlswarm.agents.planning.transition_system import TransitionSystem, TransitionSystemError
from tlswarm.core.grid import Grid

MAP = """
#####
#a.b#
#.#.#
#####
"""


def test_from_grid_states_edges_and_labels() -> None:
    grid = Grid.parse(MAP)
    ts = TransitionSystem.from_grid(grid)
    assert ts.num_states == len(grid.free_cells()) == 5
    assert not ts.weighted
    for i in range(ts.num_states):
        cell = ts.key(i)
        assert ts.index(cell) == i
        assert ts.labels(i) == grid.labels_at(cell)
        # Successors are the grid's free 4-neighbours in MOVES order (N, S, W, E).
        assert [ts.key(j) for j in ts.successors(i)] == [c for _, c in grid.neighbours(cell)]
    assert ts.labels(ts.index((1, 1))) == frozenset({"a"})
    assert ts.shape == (4, 5)


def test_from_grid_known_mask_restricts_to_known_cells() -> None:
    grid = Grid.parse(MAP)
    known = np.zeros(grid.shape, dtype=bool)
    known[1, 1:3] = True
    known[2, 1] = True
    ts = TransitionSystem.from_grid(grid, known)
    assert sorted(ts.key(i) for i in range(ts.num_states)) == [(1, 1), (1, 2), (2, 1)]
    assert ts.num_edges == 4
    with pytest.raises(TransitionSystemError, match="not a free"):
        ts.index((1, 3))
    with pytest.raises(TransitionSystemError, match="shape"):
        TransitionSystem.from_grid(grid, np.zeros((2, 2), dtype=bool))


def test_from_grid_matches_networkx_grid_graph_on_random_maps() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        free = rng.random((7, 9)) > 0.3
        labels = np.empty(free.shape, dtype=object)
        labels.fill(frozenset())
        ts = TransitionSystem.from_mask(free, labels)
        g = nx.grid_2d_graph(*free.shape)
        g.remove_nodes_from([tuple(c) for c in np.argwhere(~free).tolist()])
        edges = {(ts.key(i), ts.key(j)) for i in range(ts.num_states) for j in ts.successors(i)}
        assert edges == {(u, v) for u, v in g.edges} | {(v, u) for u, v in g.edges}


def test_from_graph_undirected_directed_weights_and_labels() -> None:
    g = nx.Graph()
    g.add_node("x", labels=["a", "b"])
    g.add_node("y", labels="c")  # a string is one name, not three letters
    g.add_node("z")
    g.add_edge("x", "y", weight=2.5)
    g.add_edge("y", "z")
    ts = TransitionSystem.from_graph(g)
    assert ts.weighted
    assert ts.names == ("x", "y", "z")
    assert ts.labels(0) == frozenset({"a", "b"})
    assert ts.labels(1) == frozenset({"c"})
    assert ts.labels(2) == frozenset()
    assert ts.successors(ts.index("y")) == [0, 2]
    y = ts.index("y")
    w = dict(zip(ts.successors(y), ts.weights[ts.indptr[y] : ts.indptr[y + 1]], strict=True))
    assert w == {0: 2.5, 2: 1.0}  # missing weights count 1, networkx's convention
    d = nx.DiGraph([(1, 2), (2, 3)])
    tsd = TransitionSystem.from_graph(d)
    assert not tsd.weighted
    assert tsd.successors(tsd.index(3)) == []
    assert tsd.successors(tsd.index(1)) == [tsd.index(2)]
    with pytest.raises(TransitionSystemError, match="node"):
        tsd.index(7)


def test_validation_rejects_inconsistent_parts() -> None:
    with pytest.raises(TransitionSystemError, match="indptr"):
        TransitionSystem(indptr=[0, 1], indices=[0], labels=[(), ()])
    with pytest.raises(TransitionSystemError, match="outside"):
        TransitionSystem(indptr=[0, 1, 1], indices=[5], labels=[(), ()])
    with pytest.raises(TransitionSystemError, match="weights"):
        TransitionSystem(indptr=[0, 1, 1], indices=[1], labels=[(), ()], weights=[1.0, 2.0])
    with pytest.raises(TransitionSystemError, match="> 0"):
        TransitionSystem(indptr=[0, 1, 1], indices=[1], labels=[(), ()], weights=[0.0])
    with pytest.raises(TransitionSystemError, match="string"):
        TransitionSystem(indptr=[0, 0], indices=[], labels=["ab"])
    with pytest.raises(TransitionSystemError, match="distinct"):
        TransitionSystem(indptr=[0, 0, 0], indices=[], labels=[(), ()], names=["u", "u"])
    with pytest.raises(TransitionSystemError, match="twice"):
        TransitionSystem(indptr=[0, 2, 2], indices=[1, 1], labels=[(), ()])
    with pytest.raises(TransitionSystemError, match="multigraph"):
        TransitionSystem.from_graph(nx.MultiGraph([(0, 1), (0, 1)]))
    ts = TransitionSystem(indptr=[0, 1, 1], indices=[1], labels=[("p",), ()])
    assert ts.index(1) == 1 and ts.key(1) == 1
    with pytest.raises(TransitionSystemError):
        ts.index(2)
    assert not ts.indices.flags.writeable
    assert len(ts.label_sets) == 2
