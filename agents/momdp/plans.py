"""Complete plans that seed HSVI's lower bound: visit the candidates, evaluated exactly.

HSVI trials follow the upper bound, which long horizons leave flat (the robot that sees x_h
almost surely finishes), so they rarely build the branches "the first candidate was empty, go
to the next room" (docs/momdp.md, Limits). This module builds two complete plans and their
exact values for every number of steps to go:

* The plan's memory is the set S of placements consistent with the x_v seen so far (stepping
  on a candidate reads it exactly, so the DFA state tells whether a region is there); noisy
  readings are ignored. A node is (x_v, S); from the start, S is the support of the belief.
* Its action heads for acceptance the shortest way were the target placement the truth: the
  likeliest of S (by the prior, among those still reachable from x_v), or in the second plan
  the nearest (short runs cannot afford the likeliest first), or (``rules=3``) in a third the
  most probable per move (prior / (1 + distance): the classic order of a search under a
  deadline), over moves that can enter no
  rejecting x_v under any placement (hazard candidates are walls to it); only when no such
  way exists does it take the shortest way under that placement (crossing a candidate it
  cannot rule out), the least risky of the moves that make progress (risk: the mass within
  S of rejecting successors).
* Its value ``values[k, n, h]`` = P(acceptance within k moves | placement h, start at node n),
  for k = 0 .. ``last`` (one sparse product per step; the plan is stationary, so the values
  grow with k and ``values[last]`` bounds every k >= last from below).

Every row is the value of a conditional plan from its x_v, so it is a lower bound at every
belief of that x_v. ``Hsvi`` takes them (``Hsvi(..., plan=...)``) as alpha-vectors of stage
min(k, last) at k steps to go: the values at stage k are the one-step backup (the plan's
action) of the values at stage k-1, and past ``last`` the lookahead from stage ``last``
reaches values[last + 1] >= values[last], so the lookahead policy still achieves the lower
bound (docs/momdp.md, "Policy").
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.sparse.csgraph import shortest_path

from tlswarm.agents.momdp.model import ACTIONS, Momdp, MomdpError

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.int64]
UNBOUNDED_STAGES = 100_000  # stages tried for P(eventually): a fixed point or PLAN_FLOATS ends
RULES = 2  # target rules, one plan each: the likeliest placement, the nearest one
MAX_RULES = 3  # the third: the placement most probable per move
PLAN_FLOATS = 3_000_000  # values kept for RULES plans (scaled by rules / RULES; then: the last)


@dataclass(frozen=True, eq=False)
class Plan:
    """A complete plan's nodes (x_v, S), actions and exact values per stage."""

    xv: Ints  # x_v of each node
    support: tuple[int, ...]  # S of each node, a bit mask over placements
    rule: Ints  # the target rule of each node's plan (0: likeliest, 1: nearest, 2: per move)
    action: Ints  # the plan's action index at each node
    values: Floats  # (last + 1, nodes, |x_h|)
    nodes_of: tuple[Ints, ...]  # per x_v: the nodes there

    @property
    def last(self) -> int:
        return int(self.values.shape[0]) - 1

    def at(self, j: int, k: int) -> tuple[Floats, int]:
        """The value rows of x_v ``j``'s nodes with ``k`` steps to go, and their stage."""
        s = min(max(k, 0), self.last)
        return self.values[s, self.nodes_of[j]], s


def _safe_moves(model: Momdp) -> npt.NDArray[np.bool_]:
    """(n, actions): moves that can enter no rejecting x_v under any placement."""
    n = model.num_states
    safe = np.ones((n, len(ACTIONS)), dtype=bool)
    for i in range(n):
        for a in range(len(ACTIONS)):
            for j, w in model.succ[i][a]:
                if model.rejecting[j] and j != i and (w > 0).any():
                    safe[i, a] = False
    return safe


def distances(model: Momdp, allowed: npt.NDArray[np.bool_] | None = None) -> Floats:
    """Fewest moves to acceptance per (x_v, placement) over the allowed moves (default: all),
    ignoring slips (inf: none)."""
    n, nh = model.num_states, model.hidden.size
    edges = [
        (i, j, w > 0)
        for i in range(n)
        for a in range(len(ACTIONS))
        if allowed is None or allowed[i, a]
        for j, w in model.succ[i][a]
        if j != i
    ]
    d = np.full((n, nh), np.inf)
    d[model.accepting] = 0.0
    if not edges:
        return d
    src = np.array([e[0] for e in edges])
    dst = np.array([e[1] for e in edges])
    pos = np.array([e[2] for e in edges])
    # Per placement, a breadth-first search (scipy's, in C) on the reversed moves from a
    # virtual node joined to every accepting x_v; its distance minus one.
    goals = np.flatnonzero(model.accepting)
    for h in range(nh):
        on = pos[:, h]
        rows = np.concatenate([dst[on], np.full(goals.size, n)])
        cols = np.concatenate([src[on], goals])
        graph = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(n + 1, n + 1))
        d[:, h] = shortest_path(graph, unweighted=True, indices=n)[:n] - 1.0
    return d


def _mask(p: Floats) -> int:
    return sum(1 << int(h) for h in np.flatnonzero(p > 0))


def build_plan(
    model: Momdp, roots: Sequence[tuple[int, float, Floats]], horizon: int, *, rules: int = RULES
) -> Plan:
    """The plan from the ``roots`` (x_v, weight, belief) and its values for 0 .. ``horizon``
    steps to go (or fewer stages: see PLAN_FLOATS; use ``horizon`` = 0 for none)."""
    nh = model.hidden.size
    prior = np.asarray(model.hidden.prior, dtype=float)
    safe = _safe_moves(model)
    dist_safe = distances(model, safe)
    dist_any = distances(model)
    bits = [1 << h for h in range(nh)]

    def _cost(i: int, a: int, t: int, dist: Floats) -> float:
        # Expected moves left were placement t the truth (a slip stays: no progress).
        return sum(float(w[t]) * min(float(dist[j, t]), 1e6) for j, w in model.succ[i][a])

    def act(i: int, s: int, rule: int) -> int:
        inside = np.array([bool(s & bits[h]) for h in range(nh)])
        reach = inside & np.isfinite(dist_any[i])
        if rule == 0 or not reach.any():
            # The likeliest placement of S that can still be reached from here (one that
            # cannot would stall the plan). It stays the target along its way (a rule that
            # preferred safely reachable ones would change with the cell and oscillate).
            t = int(np.argmax(np.where(inside, prior, -1.0) + 2.0 * reach))
        elif rule == 1:
            # The nearest one (ties: likelier): the one the run's end cuts short least.
            t = int(min(np.flatnonzero(reach), key=lambda h: (dist_any[i, h], -prior[h], h)))
        else:
            # The most probable per move (ties: the lower index).
            t = int(max(np.flatnonzero(reach), key=lambda h: (prior[h] / (1 + dist_any[i, h]), -h)))
        if np.isfinite(dist_safe[i, t]):
            moves = [a for a in range(len(ACTIONS)) if safe[i, a]]
            return min(moves, key=lambda a: (_cost(i, a, t, dist_safe), a))
        pin = np.where(inside, prior, 0.0)
        pin = pin / pin.sum()

        def risky(a: int) -> tuple[float, float, int]:
            # Progress first (waiting would be safe and never arrive), then the least risk.
            risk = sum(float(pin @ w) for j, w in model.succ[i][a] if model.rejecting[j] and j != i)
            return (_cost(i, a, t, dist_any), risk, a)

        return min(range(len(ACTIONS)), key=risky)

    index: dict[tuple[int, int, int], int] = {}
    xv: list[int] = []
    sup: list[int] = []
    node_rule: list[int] = []
    todo: deque[int] = deque()

    def node(i: int, s: int, rule: int) -> int:
        got = index.get((rule, i, s))
        if got is None:
            got = index[(rule, i, s)] = len(xv)
            xv.append(i)
            sup.append(s)
            node_rule.append(rule)
            todo.append(got)
        return got

    if not 1 <= rules <= MAX_RULES:
        raise MomdpError(f"rules must lie in 1..{MAX_RULES}, got {rules!r}")
    for rule in range(rules):
        for i, _, b in roots:
            node(i, _mask(np.asarray(b, dtype=float)), rule)
    actions: list[int] = []
    edges: list[tuple[Ints, int, int, Floats]] = []  # (placements, node, successor, weights)
    while todo:
        n = todo.popleft()  # FIFO: node n is the n-th taken
        i, s, rule = xv[n], sup[n], node_rule[n]
        a = 0 if model.terminal(i) else act(i, s, rule)
        actions.append(a)  # nodes are taken in creation order
        for j, w in model.succ[i][a]:
            m = _mask(w)
            # S after seeing j; a placement outside S (empty: S restarts) still follows a
            # fixed rule, so every row is some plan's value.
            n2 = node(j, s & m or m, rule)
            nz = np.flatnonzero(w > 0)
            edges.append((nz, n, n2, w[nz]))
    nn = len(xv)
    r = np.concatenate([hs * nn + n for hs, n, _, _ in edges])
    c = np.concatenate([hs * nn + n2 for hs, _, n2, _ in edges])
    w_all = np.concatenate([w for _, _, _, w in edges])
    step = sp.csr_matrix((w_all, (r, c)), shape=(nn * nh, nn * nh))
    acc = model.accepting[np.array(xv)].astype(float)
    v = np.tile(acc, nh)  # placement-major: index h * nn + node
    last = max(0, min(int(horizon), PLAN_FLOATS * rules // RULES // max(1, nn * nh) - 1))
    out = [v.reshape(nh, nn).T.copy()]
    for _ in range(last):
        nxt = step @ v
        if np.array_equal(nxt, v):
            break  # a fixed point: every later stage has the same values
        v = nxt
        out.append(v.reshape(nh, nn).T.copy())
    xs = np.array(xv, dtype=np.int64)
    nodes_of = [np.zeros(0, dtype=np.int64) for _ in range(model.num_states)]
    order = np.argsort(xs, kind="stable")
    for j in np.unique(xs):
        nodes_of[int(j)] = order[xs[order] == j]
    return Plan(
        xv=xs,
        support=tuple(sup),
        rule=np.array(node_rule, dtype=np.int64),
        action=np.array(actions, dtype=np.int64),
        values=np.stack(out),
        nodes_of=tuple(nodes_of),
    )
