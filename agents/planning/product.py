"""Product of a transition system with a DFA (Def. 2.11): minimum-cost paths whose word is good.

Semantics (DESIGN.md §5): a path s0 s1 ... sn generates the word l(s0) l(s1) ... l(sn); it
satisfies the task when that word is a good prefix, i.e. the DFA run on it ends in an accepting
state. The cost of a path is its number of moves, or the sum of its edge weights on a weighted
system. Product states are numbered ``p = s * n_dfa + q`` and never built as Python objects:

* unit costs: a level-synchronous breadth-first search whose frontier is a numpy array of
  product states; each level expands every frontier state's successors at once;
* weights: the product's CSR matrix (built once per planner and cached) handed to
  ``scipy.sparse.csgraph.dijkstra``.

Product states whose DFA state is rejecting (a bad prefix) are never entered; accepting ones are
goals and never expanded. Ties between equally cheap unit-cost paths are broken like a FIFO
breadth-first search that expands successors in CSR order (N, S, W, E on grids) and stops at the
first accepting product state it dequeues; weighted ties go to the accepting product state with
the smallest index, reached along scipy's (deterministic) predecessor tree.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.errors import TlswarmError
from agents.logic.dfa import DFA
from agents.planning.transition_system import TransitionSystem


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
    dist: np.ndarray
    goal: tuple[int, int] | None
    parent: np.ndarray

    def reached(self) -> np.ndarray:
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
    once; on weighted systems the product's CSR matrix is built on first use and cached.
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
        self._product: Any = None  # scipy.sparse.csr_matrix, built on first weighted query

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

    def reach(self, state: Any, dfa_state: int, *, stop_at_goal: bool = False) -> Reach:
        """The reachable product from ``(state, dfa_state)`` (for frontier ranking).

        With ``stop_at_goal`` a unit-cost search stops at the first goal, so the result is
        complete only when ``goal`` is None.
        """
        s = self.ts.index(state)
        q = self._check_q(dfa_state)
        dist, parent, goal = self._search(s * self._n_q + q, stop_at_goal=stop_at_goal)
        n_q = self._n_q
        return Reach(
            planner=self,
            dist=dist.reshape(-1, n_q),
            parent=parent,
            goal=None if goal < 0 else (goal // n_q, goal % n_q),
        )

    # -- internals --------------------------------------------------------------------------
    def _check_q(self, dfa_state: int) -> int:
        q = int(dfa_state)
        if not 0 <= q < self._n_q:
            raise PlanningError(f"DFA state {dfa_state} is outside 0..{self._n_q - 1}")
        return q

    def _plan(self, s: int, q: int) -> Plan:
        n_q = self._n_q
        src = s * n_q + q
        if self.rejecting[q]:
            return Plan(satisfiable=False, cost=None, path=[], states=[], dfa_states=[])
        dist, parent, goal = self._search(src, stop_at_goal=True)
        if goal < 0:
            return Plan(satisfiable=False, cost=None, path=[], states=[], dfa_states=[])
        chain = []
        p = goal
        while p >= 0:
            chain.append(p)
            p = int(parent[p])
        chain.reverse()
        states = [pp // n_q for pp in chain]
        cost = dist[goal]
        return Plan(
            satisfiable=True,
            cost=int(cost) if dist.dtype.kind == "i" else float(cost),
            path=[self.ts.key(i) for i in states],
            states=states,
            dfa_states=[pp % n_q for pp in chain],
        )

    def _search(self, src: int, *, stop_at_goal: bool) -> tuple[np.ndarray, np.ndarray, int]:
        if self.ts.weights is None:
            return self._bfs(src, stop_at_goal)
        return self._dijkstra(src)

    def _bfs(self, src: int, stop_at_goal: bool) -> tuple[np.ndarray, np.ndarray, int]:
        n_q = self._n_q
        size = self.ts.num_states * n_q
        dist = np.full(size, -1, dtype=np.int32)
        parent = np.full(size, -1, dtype=np.int64)
        dist[src] = 0
        if self.accepting[src % n_q]:
            return dist, parent, src
        if self.rejecting[src % n_q]:
            return dist, parent, -1
        indptr, indices, label_of, step = self.ts.indptr, self.ts.indices, self._label_of, self.step
        rejecting, accepting = self.rejecting, self.accepting
        frontier = np.array([src], dtype=np.int64)
        goal = -1
        level = 0
        while frontier.size:
            level += 1
            s = frontier // n_q
            q = frontier - s * n_q
            first_edge = indptr[s]
            deg = indptr[s + 1] - first_edge
            total = int(deg.sum())
            if total == 0:
                break
            # One row per (frontier state, successor), in frontier order then CSR order: the
            # order in which a FIFO search would generate them.
            owner = np.repeat(np.arange(frontier.size), deg)
            offset = np.arange(total) - np.repeat(np.cumsum(deg) - deg, deg)
            t = indices[first_edge[owner] + offset]
            nq = step[q[owner], label_of[t]]
            child = t * n_q + nq
            keep = (dist[child] < 0) & ~rejecting[nq]
            child = child[keep]
            if not child.size:
                break
            owner = owner[keep]
            # First generation of each new product state wins, and the next frontier keeps
            # generation order, exactly as a FIFO queue would.
            _, first = np.unique(child, return_index=True)
            first.sort()
            new = child[first]
            dist[new] = level
            parent[new] = frontier[owner[first]]
            done = accepting[new % n_q]
            if done.any():
                if goal < 0:
                    goal = int(new[int(np.argmax(done))])
                if stop_at_goal:
                    break
            frontier = new[~done]
        return dist, parent, goal

    def _product_matrix(self) -> Any:
        # scipy is imported only here: unit-cost planning (every robot tick) does not need it,
        # and it costs a robot process tens of megabytes and a second of start-up.
        import scipy.sparse as sp

        if self._product is None:
            ts, n_q = self.ts, self._n_q
            assert ts.weights is not None
            live = np.flatnonzero(~self.accepting & ~self.rejecting)
            src_state = np.repeat(np.arange(ts.num_states), np.diff(ts.indptr))
            # Every (edge, live DFA state) pair becomes one product edge.
            e = np.repeat(np.arange(ts.num_edges), live.size)
            q = np.tile(live, ts.num_edges)
            t = ts.indices[e]
            nq = self.step[q, self._label_of[t]]
            keep = ~self.rejecting[nq]
            rows = src_state[e[keep]] * n_q + q[keep]
            cols = t[keep] * n_q + nq[keep]
            w = ts.weights[e[keep]]
            # Parallel edges would be summed by scipy: keep the cheapest of each pair instead.
            order = np.lexsort((w, cols, rows))
            rows, cols, w = rows[order], cols[order], w[order]
            first = np.ones(rows.size, dtype=bool)
            first[1:] = (rows[1:] != rows[:-1]) | (cols[1:] != cols[:-1])
            size = ts.num_states * n_q
            self._product = sp.csr_matrix(
                (w[first], (rows[first], cols[first])), shape=(size, size)
            )
        return self._product

    def _dijkstra(self, src: int) -> tuple[np.ndarray, np.ndarray, int]:
        n_q = self._n_q
        size = self.ts.num_states * n_q
        if self.accepting[src % n_q]:
            dist = np.full(size, np.inf)
            dist[src] = 0.0
            return dist, np.full(size, -1, dtype=np.int64), src
        from scipy.sparse.csgraph import dijkstra

        dist, pred = dijkstra(self._product_matrix(), indices=src, return_predecessors=True)
        parent = np.where(pred < 0, -1, pred).astype(np.int64)
        goals = np.flatnonzero(self.accepting[np.arange(size) % n_q] & np.isfinite(dist))
        goal = -1
        if goals.size:
            goal = int(goals[int(np.argmin(dist[goals]))])  # argmin: smallest index on ties
        return dist, parent, goal


def plan(ts: TransitionSystem, dfa: DFA, start: Any) -> Plan:
    """Minimum-cost path from ``start`` whose word is a good prefix of the DFA's task."""
    return ProductPlanner(ts, dfa).plan(start)


def plan_from(ts: TransitionSystem, dfa: DFA, state: Any, dfa_state: int) -> Plan:
    """Minimum-cost continuation for a robot in ``state`` whose DFA is already in ``dfa_state``."""
    return ProductPlanner(ts, dfa).plan_from(state, dfa_state)
