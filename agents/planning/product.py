"""Product of a transition system with a DFA (Def. 2.11): minimum-cost paths whose word is good.

Semantics (DESIGN.md §5): a path s0 s1 ... sn generates the word l(s0) l(s1) ... l(sn); it
satisfies the task when that word is a good prefix, i.e. the DFA run on it ends in an accepting
state. The cost of a path is its number of moves, or the sum of its edge weights on a weighted
system. Product states are numbered ``p = s * n_dfa + q``; the product is never a Python graph
of tuples but one CSR matrix, built with numpy from the system's CSR arrays and a DFA step table
per (DFA state, distinct label) -- once per planner, then reused by every query:

* unit costs: a FIFO search over the CSR arrays (Python, then numpy) while it has reached at
  most ``PYTHON_BFS_NODES`` product states, else ``scipy.sparse.csgraph.breadth_first_order``
  (in C; the planner then stays with it). Both give the same order and predecessors. A robot
  process (``avoid_scipy``) never hands a search to scipy below 262,144 product states:
  scipy.sparse costs ~11 MB in every robot that imports it (issue 15's memory target);
* weights: ``scipy.sparse.csgraph.dijkstra``.

Product states whose DFA state is rejecting (a bad prefix) are never entered; accepting ones are
goals and have no outgoing edges. Ties between equally cheap unit-cost paths are broken like a
FIFO breadth-first search that expands successors in CSR order (N, S, W, E on grids) and stops at
the first accepting product state it dequeues; weighted ties go to the accepting product state
with the smallest index, reached along scipy's (deterministic) predecessor tree.
"""

from __future__ import annotations

import importlib
import os
import sys
import types
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.core.errors import TlswarmError

# Product states a search may reach without scipy before the planner hands it to scipy's C
# search. On examples/swarm.toml a robot's searches reach ~1,300 states: 0.07 ms in Python,
# 0.02 in scipy; past ~16k states the work wasted before switching stops being negligible.
PYTHON_BFS_NODES = 1 << 14
# Queue segments at least this long are dequeued in numpy, shorter ones in Python (~0.6 us a
# node in Python against ~40 us a numpy step plus ~0.05 us a node).
_WIDE_SEGMENT = 128
# Products up to this many states are searched without scipy whatever they reach, when a
# process asks for it (``avoid_scipy``): robot processes, where scipy.sparse would cost ~11 MB
# in each of many processes (issue 15), for a search 2-10x slower than scipy's on big products.
_WITHOUT_SCIPY_UP_TO = 0


def avoid_scipy(up_to_states: int = 1 << 18) -> None:
    """Search products of up to ``up_to_states`` states without importing scipy (this process).

    The answers are the same either way (tests/agents/planning/test_fifo_search.py).
    """
    global _WITHOUT_SCIPY_UP_TO
    _WITHOUT_SCIPY_UP_TO = up_to_states


class PlanningError(TlswarmError):
    """A planning query was malformed (e.g. a DFA state outside the automaton)."""


@dataclass(frozen=True, kw_only=True)
class Plan:
    """The answer of a planning query.

    ``path`` holds state keys (cells on grids, node names on graphs) starting at the start;
    ``states`` the same path as state indices; ``dfa_states[i]`` the DFA state after reading the
    letter of ``path[i]`` (for ``plan_from`` the first entry is the given DFA state). When the task
    is unsatisfiable ``cost`` is None and the lists are empty.
    """

    satisfiable: bool
    cost: int | float | None
    path: list[Any]
    states: list[int]
    dfa_states: list[int]


@dataclass(frozen=True, kw_only=True, eq=False)
class Reach:
    """Everything reachable in the product from one product state (accepting ones not expanded).

    ``dist[s, q]`` is the least cost to stand in state ``s`` with DFA state ``q`` (-1 for unit
    costs, ``inf`` for weights, when unreachable). ``goal`` is the cheapest accepting product
    state ``(s, q)`` or None.
    """

    planner: ProductPlanner
    dist: npt.NDArray[np.int64] | npt.NDArray[np.float64]  # int64 for unit costs
    goal: tuple[int, int] | None
    parent: npt.NDArray[np.int64]

    def reached(self) -> npt.NDArray[np.bool_]:
        """Boolean (states, dfa states) mask of reached product states."""
        return self.dist >= 0 if self.dist.dtype.kind == "i" else np.isfinite(self.dist)

    def path_to(self, state: int, dfa_state: int) -> list[int]:
        """State indices of the recorded cheapest path to a reached product state."""
        n_q = self.planner.dfa.num_states
        p = int(state) * n_q + int(dfa_state)
        if not self.reached()[state, dfa_state]:
            raise PlanningError(f"product state ({state}, {dfa_state}) was not reached")
        out = []
        while p >= 0:
            out.append(p)
            p = int(self.parent[p])
        out.reverse()
        return [pp // n_q for pp in out]


class ProductPlanner:
    """Plans on the product of one transition system with one DFA; reuse it across calls.

    Construction precomputes the DFA step for each (DFA state, distinct label set) of the system
    once; the product's CSR matrix is built on the first query and cached, so repeated queries
    (a robot replanning every tick on the same map) cost one C-level search each.
    """

    def __init__(self, ts: TransitionSystem, dfa: DFA) -> None:
        self.ts = ts
        self.dfa = dfa
        n_q = dfa.num_states
        self._n_q = n_q
        letters = np.array([dfa.letter(s) for s in ts.label_sets], dtype=np.int64)
        # step[q, c]: the DFA state after reading label class c in state q.
        self.step = np.asarray(dfa.delta, dtype=np.int64)[:, letters].reshape(n_q, letters.size)
        self.accepting = np.zeros(n_q, dtype=bool)
        self.accepting[list(dfa.accepting)] = True
        self.rejecting = np.zeros(n_q, dtype=bool)
        self.rejecting[list(dfa.rejecting)] = True
        self._label_of = ts.label_of
        self._csr: _CSR | None = None  # the product's CSR arrays, built on first query
        self._product: Any = None  # the same as a scipy.sparse.csr_matrix, on demand
        self._big = False  # a search here outgrew PYTHON_BFS_NODES: scipy from now on

    # -- public queries ---------------------------------------------------------------------
    def initial_dfa_state(self, start: Any) -> int:
        """The DFA state after reading the start state's own letter l(s0)."""
        s = self.ts.index(start)
        return int(self.step[self.dfa.initial, self._label_of[s]])

    def plan(self, start: Any) -> Plan:
        """Minimum-cost path from ``start`` whose word l(s0)...l(sn) is a good prefix."""
        s = self.ts.index(start)
        return self._plan(s, int(self.step[self.dfa.initial, self._label_of[s]]))

    def plan_from(self, state: Any, dfa_state: int) -> Plan:
        """Like ``plan`` for a robot in ``state`` that has already read its way to ``dfa_state``.

        The next letters are the labels of the states entered; the current state's label is not
        read again.
        """
        return self._plan(self.ts.index(state), self._check_q(dfa_state))

    def reach(self, state: Any, dfa_state: int) -> Reach:
        """Everything reachable in the product from ``(state, dfa_state)`` (frontier ranking)."""
        s = self.ts.index(state)
        q = self._check_q(dfa_state)
        n_q = self._n_q
        src = s * n_q + q
        dist: npt.NDArray[np.int64] | npt.NDArray[np.float64]
        if self.ts.weights is None:
            order, parent = self._bfs(src)
            dist = _depths(parent, order, self.ts.num_states * n_q)
            goal = self._first_goal(order)
        else:
            costs, parent = self._dijkstra(src)
            dist = costs
            goal = self._cheapest_goal(costs)
        return Reach(
            planner=self,
            dist=dist.reshape(-1, n_q),
            parent=parent,
            goal=None if goal < 0 else (goal // n_q, goal % n_q),
        )

    def matrix(self) -> Any:
        """The product as a ``scipy.sparse.csr_matrix`` (built on first use, then cached).

        Row ``s * n_dfa + q`` lists the successors ``(t, step(q, l(t)))`` of state ``s`` in CSR
        order, with the edge's weight (1 on unit-cost systems); rows of accepting and rejecting
        DFA states are empty and no edge enters a rejecting one.
        """
        if self._product is None:
            import scipy.sparse as sp

            csr = self._arrays()
            size = csr.indptr.size - 1
            data = np.ones(csr.indices.size) if csr.data is None else csr.data
            self._product = sp.csr_matrix((data, csr.indices, csr.indptr), shape=(size, size))
        return self._product

    def _arrays(self) -> _CSR:
        if self._csr is None:
            self._csr = self._build()
        return self._csr

    # -- internals --------------------------------------------------------------------------
    def _check_q(self, dfa_state: int) -> int:
        q = int(dfa_state)
        if not 0 <= q < self._n_q:
            raise PlanningError(f"DFA state {dfa_state} is outside 0..{self._n_q - 1}")
        return q

    def _build(self) -> _CSR:
        ts, n_q = self.ts, self._n_q
        n, n_e = ts.num_states, ts.num_edges
        deg = np.diff(ts.indptr)
        src = np.repeat(np.arange(n, dtype=np.int64), deg)  # source state of each edge
        t = ts.indices
        child_q = self.step[:, self._label_of[t]].T  # (edges, dfa states)
        live = ~self.accepting & ~self.rejecting
        ok = live[None, :] & ~self.rejecting[child_q]
        # Row-major product layout: state s, then DFA state q, then s's edges in CSR order.
        # Entry (e, q) lands at n_q * indptr[s] + q * deg[s] + (e - indptr[s]); no sort needed.
        first = ts.indptr[src]
        slot = n_q * first + (np.arange(n_e) - first)
        pos = slot[:, None] + np.arange(n_q)[None, :] * deg[src][:, None]
        size = n_e * n_q
        layout_ok = np.zeros(size, dtype=bool)
        layout_ok[pos] = ok
        layout_child = np.empty(size, dtype=np.int64)
        layout_child[pos] = t[:, None] * n_q + child_q
        rows = src[:, None] * n_q + np.arange(n_q)[None, :]
        counts = np.bincount(rows[ok], minlength=n * n_q)
        indptr = np.zeros(n * n_q + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        indices = layout_child[layout_ok]
        data: npt.NDArray[np.float64] | None
        if ts.weights is None:
            data = None  # unit weights: ones, made only for scipy (8 bytes an edge)
        else:
            layout_w = np.empty(size, dtype=np.float64)
            layout_w[pos] = np.broadcast_to(ts.weights[:, None], (n_e, n_q))
            data = layout_w[layout_ok]
        index_type = np.int32 if max(n * n_q, indices.size) < 2**31 - 1 else np.int64
        return _CSR(indptr=indptr.astype(index_type), indices=indices.astype(index_type), data=data)

    def _bfs(self, src: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """BFS order and parents (-1 for none) from one product state."""
        if not self._big:
            csr = self._arrays()
            size = csr.indptr.size - 1
            light = size <= _WITHOUT_SCIPY_UP_TO
            found = fifo_search(csr.indptr, csr.indices, src, size if light else PYTHON_BFS_NODES)
            if found is not None:
                return found
            self._big = True
        breadth_first_order = _breadth_first_order()
        order, pred = breadth_first_order(
            self.matrix(), src, directed=True, return_predecessors=True
        )
        return order.astype(np.int64), np.where(pred < 0, -1, pred).astype(np.int64)

    def _dijkstra(self, src: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        from scipy.sparse.csgraph import dijkstra

        dist, pred = dijkstra(self.matrix(), indices=src, return_predecessors=True)
        return dist, np.where(pred < 0, -1, pred).astype(np.int64)

    def _first_goal(self, order: npt.NDArray[np.int64]) -> int:
        done = self.accepting[order % self._n_q]
        return int(order[int(np.argmax(done))]) if done.any() else -1

    def _cheapest_goal(self, dist: npt.NDArray[np.float64]) -> int:
        size = dist.size
        goals = np.flatnonzero(self.accepting[np.arange(size) % self._n_q] & np.isfinite(dist))
        if not goals.size:
            return -1
        return int(goals[int(np.argmin(dist[goals]))])  # argmin: smallest index on ties

    def _plan(self, s: int, q: int) -> Plan:
        n_q = self._n_q
        none = Plan(satisfiable=False, cost=None, path=[], states=[], dfa_states=[])
        if self.rejecting[q]:
            return none
        src = s * n_q + q
        if self.accepting[q]:
            chain = [src]
            cost: int | float = 0 if self.ts.weights is None else 0.0
        else:
            if self.ts.weights is None:
                order, parent = self._bfs(src)
                goal = self._first_goal(order)
            else:
                dist, parent = self._dijkstra(src)
                goal = self._cheapest_goal(dist)
            if goal < 0:
                return none
            chain = []
            p = goal
            while p >= 0:
                chain.append(p)
                p = int(parent[p])
            chain.reverse()
            cost = len(chain) - 1 if self.ts.weights is None else float(dist[goal])
        states = [pp // n_q for pp in chain]
        return Plan(
            satisfiable=True,
            cost=cost,
            path=[self.ts.key(i) for i in states],
            states=states,
            dfa_states=[pp % n_q for pp in chain],
        )


@dataclass(frozen=True, kw_only=True, eq=False)
class _CSR:
    """A product's CSR arrays: row p's successors are ``indices[indptr[p]:indptr[p + 1]]``."""

    indptr: npt.NDArray[np.integer[Any]]
    indices: npt.NDArray[np.integer[Any]]
    data: npt.NDArray[np.float64] | None  # edge weights; None: all 1


def fifo_search(
    indptr: npt.NDArray[np.integer[Any]],
    indices: npt.NDArray[np.integer[Any]],
    src: int,
    limit: int,
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]] | None:
    """Breadth-first order and predecessors (-1: none) from ``src``, as scipy's FIFO search
    gives them (successors in CSR order, first discoverer is the parent); None once more than
    ``limit`` nodes are reached, so that the caller can hand a large search to C.

    The queue is dequeued a segment at a time (``_expand``): narrow segments in Python
    (memoryviews give the loop plain ints without a ``tolist`` copy of the product), wide ones
    in numpy, whose fixed ~40 us a step only pays off over many nodes.
    """
    starts, targets = memoryview(indptr.data), memoryview(indices.data)
    n = len(starts) - 1
    seen_bytes = bytearray(n)
    seen_bytes[src] = 1
    seen = np.frombuffer(seen_bytes, dtype=np.bool_)  # the same memory, for numpy's steps
    nodes: list[Any] = [[src]]
    parents: list[Any] = [[-1]]
    segment: Any = [src]
    found: Any
    by: Any
    size = 1
    while len(segment):
        if len(segment) < _WIDE_SEGMENT:
            segment = segment if isinstance(segment, list) else segment.tolist()
            found, by = [], []
            for u in segment:
                for v in targets[starts[u] : starts[u + 1]]:
                    if not seen_bytes[v]:
                        seen_bytes[v] = 1
                        found.append(v)
                        by.append(u)
        else:
            wide = np.asarray(segment, dtype=np.int64)
            found, by = _expand(indptr, indices, wide, seen)
        nodes.append(found)
        parents.append(by)
        segment = found
        size += len(found)
        if size > limit:
            return None
    reached = np.concatenate([np.asarray(part, dtype=np.int64) for part in nodes])
    pred = np.full(n, -1, dtype=np.int64)
    pred[reached] = np.concatenate([np.asarray(part, dtype=np.int64) for part in parents])
    return reached, pred


def _expand(
    indptr: npt.NDArray[np.integer[Any]],
    indices: npt.NDArray[np.integer[Any]],
    segment: npt.NDArray[np.int64],
    seen: npt.NDArray[np.bool_],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Dequeue a whole queue segment at once: the nodes FIFO appends meanwhile, in order, and
    their parents (``seen`` is updated).

    FIFO appends, while it dequeues ``segment`` in order, each unseen successor (CSR order) the
    first time it meets it; so the segment's successors concatenated in that order, unseen ones
    kept at their first occurrence, are exactly the next stretch of the queue.
    """
    first = indptr[segment].astype(np.int64)
    degree = indptr[segment + 1] - first
    total = int(degree.sum())
    ends = np.cumsum(degree)
    successors = indices[np.arange(total) + np.repeat(first - (ends - degree), degree)]
    fresh = ~seen[successors]
    found = successors[fresh].astype(np.int64)
    by = np.repeat(segment, degree)[fresh]
    _, at = np.unique(found, return_index=True)
    if at.size != found.size:  # two segment nodes share an unseen successor
        at.sort()
        found, by = found[at], by[at]
    seen[found] = True
    return found, by


def _breadth_first_order() -> Any:
    """scipy's ``breadth_first_order``, loaded without the rest of ``scipy.sparse.csgraph``.

    The package's ``__init__`` also imports its Laplacian, hence ``scipy.sparse.linalg``:
    12 MB in every robot process for a planner that needs one C search (issue 15's memory
    target). The traversal module is loaded under a placeholder package that is removed at
    once, so a later ``import scipy.sparse.csgraph`` runs the real ``__init__`` (which finds
    the traversal module already loaded). Any surprise (another scipy layout) takes the
    plain import.
    """
    loaded = sys.modules.get("scipy.sparse.csgraph._traversal")
    if loaded is None and "scipy.sparse.csgraph" not in sys.modules:
        try:
            import scipy.sparse  # the traversal's own validation needs it

            folder = os.path.join(os.path.dirname(scipy.sparse.__file__), "csgraph")
            placeholder = types.ModuleType("scipy.sparse.csgraph")
            placeholder.__path__ = [folder]
            sys.modules["scipy.sparse.csgraph"] = placeholder
            try:
                loaded = importlib.import_module("scipy.sparse.csgraph._traversal")
            finally:
                if sys.modules.get("scipy.sparse.csgraph") is placeholder:
                    del sys.modules["scipy.sparse.csgraph"]
        except Exception:
            loaded = None
    if loaded is not None and hasattr(loaded, "breadth_first_order"):
        return loaded.breadth_first_order
    from scipy.sparse.csgraph import breadth_first_order

    return breadth_first_order


def _depths(
    parent: npt.NDArray[np.int64], order: npt.NDArray[np.int64], size: int
) -> npt.NDArray[np.int64]:
    """Tree depth of every node in ``order`` (-1 elsewhere), by pointer jumping.

    Each round adds the distance to the current jump target and doubles the jump, so a tree of
    depth d needs about log2(d) vectorised rounds instead of a Python walk per node.
    """
    up = parent.copy()
    depth = np.full(size, -1, dtype=np.int64)
    depth[order] = (up[order] >= 0).astype(np.int64)
    active = order[up[order] >= 0]
    while active.size:
        target = up[active]
        depth[active] = depth[active] + depth[target]
        up[active] = up[target]
        active = active[up[active] >= 0]
    return depth


def plan(ts: TransitionSystem, dfa: DFA, start: Any) -> Plan:
    """Minimum-cost path from ``start`` whose word is a good prefix of the DFA's task."""
    return ProductPlanner(ts, dfa).plan(start)


def plan_from(ts: TransitionSystem, dfa: DFA, state: Any, dfa_state: int) -> Plan:
    """Minimum-cost continuation for a robot in ``state`` whose DFA is already in ``dfa_state``."""
    return ProductPlanner(ts, dfa).plan_from(state, dfa_state)
