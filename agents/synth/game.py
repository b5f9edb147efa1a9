"""The synthesis game on DFA x transition system and its robot attractor (sparse, vectorised)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.agents.synth.spec import Spec, SynthInputError
from tlswarm.core.grid import MOVES

Int64s = npt.NDArray[np.int64]
Bools = npt.NDArray[np.bool_]

# Robot moves on a map, by code; "stay" first so that a tie between equally fast answers keeps
# the robot where it is (and a won play idles in place).
MOVE_NAMES: tuple[str, ...] = ("stay", *MOVES)


def _frozen(arr: npt.NDArray[np.generic]) -> npt.NDArray[np.generic]:
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Groups:
    """A free arena's robot nodes by letter class: robot node ``r`` has exactly the edges of
    group ``of_row[r]`` (a group id ``q * n_in + i_c``), whose CSR slice
    ``ptr[g]..ptr[g+1]`` lists them (``target``, ``choice``). Many letters share one group
    (a state reads few inputs), so the game is solved on the groups; the per-node edge arrays
    are built only when read."""

    of_row: Int64s
    ptr: Int64s
    target: Int64s
    choice: Int64s


@dataclass(frozen=True, eq=False)
class Arena:
    """A turn-based game graph: environment nodes, each with one robot node per input letter.

    Environment node ``e`` offers the letters ``0..n_in-1``; robot node ``r = e * n_in + i``
    answers with one of its edges ``indptr[r]..indptr[r+1]`` to environment node
    ``target[k]``; ``choice[k]`` names the answer (an output letter without a map, a move code
    of ``MOVE_NAMES`` with one) and ``emitted[k]`` the robot's output letter on that edge.
    ``goal`` marks the environment nodes whose DFA state is accepting. ``cell[e]`` / ``dfa[e]``
    say which (transition-system state, DFA state) a node stands for. A free arena (no map)
    may merge answers with one successor into one edge; it then keeps ``answers[i, o]`` (the
    DFA letter of input ``i`` with output ``o``) and ``delta`` so every answer can be replayed.
    """

    n_env: int
    n_in: int
    indptr: Int64s
    target: Int64s
    choice: Int64s
    emitted: Int64s
    goal: Bools
    cell: Int64s
    dfa: Int64s
    initial: int
    ts: TransitionSystem | None
    answers: Int64s | None
    delta: npt.NDArray[np.integer] | None
    groups: Groups | None

    def __init__(
        self,
        *,
        n_in: int,
        indptr: Int64s,
        target: Int64s,
        choice: Int64s,
        emitted: Int64s,
        goal: Bools,
        cell: Int64s,
        dfa: Int64s,
        initial: int,
        ts: TransitionSystem | None = None,
        answers: Int64s | None = None,
        delta: npt.NDArray[np.integer] | None = None,
    ) -> None:
        n_env = int(goal.size)
        if indptr.size != n_env * n_in + 1 or not target.size == choice.size == emitted.size:
            raise ValueError("arena arrays have inconsistent sizes")
        if target.size and (target.min() < 0 or target.max() >= n_env):
            raise ValueError("arena edge target out of range")
        if np.any(np.diff(indptr) < 0) or indptr[0] != 0 or indptr[-1] != target.size:
            raise ValueError("arena indptr is not a CSR pointer array")
        if not 0 <= initial < n_env:
            raise ValueError("arena initial node out of range")
        object.__setattr__(self, "n_env", n_env)
        object.__setattr__(self, "n_in", int(n_in))
        for name, arr in (
            ("indptr", indptr),
            ("target", target),
            ("choice", choice),
            ("emitted", emitted),
            ("goal", goal),
            ("cell", cell),
            ("dfa", dfa),
        ):
            object.__setattr__(self, name, _frozen(np.array(arr, copy=True)))
        object.__setattr__(self, "initial", int(initial))
        object.__setattr__(self, "ts", ts)
        object.__setattr__(self, "answers", None if answers is None else _frozen(answers.copy()))
        # The DFA's table is already read-only and may be large (states x 2**k): shared, not
        # copied.
        if delta is not None and delta.flags.writeable:
            delta = delta.copy()
            delta.setflags(write=False)
        object.__setattr__(self, "delta", delta)
        object.__setattr__(self, "groups", None)

    def __getattr__(self, name: str) -> Int64s:
        """``target``, ``choice`` and ``emitted`` of a grouped arena, expanded on first read
        (each robot node's row is its group's; nothing in solving or extraction needs them)."""
        groups = self.__dict__.get("groups")
        if groups is None or name not in ("target", "choice", "emitted"):
            raise AttributeError(name)
        edges, _ = _gather(groups.ptr, groups.of_row)
        target: Int64s = groups.target[edges]
        choice: Int64s = groups.choice[edges]
        target.setflags(write=False)
        choice.setflags(write=False)
        object.__setattr__(self, "target", target)
        object.__setattr__(self, "choice", choice)
        object.__setattr__(self, "emitted", choice)
        return target if name == "target" else choice

    @classmethod
    def trusted(
        cls,
        *,
        n_in: int,
        indptr: Int64s,
        target: Int64s,
        choice: Int64s,
        goal: Bools,
        initial: int,
        answers: Int64s,
        delta: npt.NDArray[np.integer],
    ) -> Arena:
        """A free arena from arrays built here (read-only, consistent): the constructor's checks
        and copies cost more than a small game's solving."""
        self = object.__new__(cls)
        n_env = int(goal.size)
        dfa = np.arange(n_env, dtype=np.int64)
        cell = np.zeros(n_env, dtype=np.int64)
        for arr in (goal, dfa, cell, answers):
            arr.setflags(write=False)
        for name, value in (
            ("n_env", n_env),
            ("n_in", int(n_in)),
            ("indptr", indptr),
            ("target", target),
            ("choice", choice),
            ("emitted", choice),
            ("goal", goal),
            ("cell", cell),
            ("dfa", dfa),
            ("initial", int(initial)),
            ("ts", None),
            ("answers", answers),
            ("delta", delta),
            ("groups", None),
        ):
            object.__setattr__(self, name, value)
        return self

    @classmethod
    def grouped(
        cls,
        *,
        n_in: int,
        indptr: Int64s,
        groups: Groups,
        goal: Bools,
        initial: int,
        answers: Int64s,
        delta: npt.NDArray[np.integer],
    ) -> Arena:
        """A free arena kept by letter class (``groups``); ``indptr`` is the per-node CSR
        pointer of the expanded edges."""
        for arr in (indptr, groups.of_row, groups.ptr, groups.target, groups.choice):
            arr.setflags(write=False)
        self = object.__new__(cls)
        n_env = int(goal.size)
        for name, value in (
            ("n_env", n_env),
            ("n_in", int(n_in)),
            ("indptr", indptr),
            ("goal", _frozen(goal)),
            ("cell", _frozen(np.zeros(n_env, dtype=np.int64))),
            ("dfa", _frozen(np.arange(n_env, dtype=np.int64))),
            ("initial", int(initial)),
            ("ts", None),
            ("answers", _frozen(answers)),
            ("delta", delta),
            ("groups", groups),
        ):
            object.__setattr__(self, name, value)
        return self

    def edge_target(self, edges: Int64s) -> Int64s:
        """``target[edges]``, without expanding a grouped arena."""
        return self._edge_field(edges, "target")

    def edge_choice(self, edges: Int64s) -> Int64s:
        """``choice[edges]``, without expanding a grouped arena."""
        return self._edge_field(edges, "choice")

    def edge_emitted(self, edges: Int64s) -> Int64s:
        """``emitted[edges]``, without expanding a grouped arena."""
        return self._edge_field(edges, "emitted")

    def _edge_field(self, edges: Int64s, name: str) -> Int64s:
        groups = self.groups
        if groups is None or name in self.__dict__:
            out: Int64s = getattr(self, name)[edges]
            return out
        # every robot row has an edge, so an edge's row is the last row starting at or before it
        rows = np.searchsorted(self.indptr, edges, side="right") - 1
        at = groups.ptr[groups.of_row[rows]] + (edges - self.indptr[rows])
        out = (groups.target if name == "target" else groups.choice)[at]
        return out

    @property
    def n_robot(self) -> int:
        return self.n_env * self.n_in

    @property
    def num_edges(self) -> int:
        return int(self.indptr[-1])

    def row(self, r: int) -> slice:
        return slice(int(self.indptr[r]), int(self.indptr[r + 1]))


@dataclass(frozen=True)
class Gate:
    """A door on the map: transition-system ``states`` that cannot be entered from outside
    while input bit ``bit`` (the door's "open" input) is false."""

    states: tuple[int, ...]
    bit: int


def move_codes(ts: TransitionSystem) -> tuple[Int64s, Int64s, Int64s]:
    """Every state's answers: ``(ptr, to, code)``, stay first, then its successors in CSR order.

    ``code`` is the index in ``MOVE_NAMES`` for grid systems (from the cell offset), else
    ``1 + k`` for the ``k``-th successor.
    """
    n = ts.num_states
    deg = np.diff(ts.indptr)
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(deg + 1, out=ptr[1:])
    to = np.empty(int(ptr[-1]), dtype=np.int64)
    code = np.zeros_like(to)
    src = np.repeat(np.arange(n, dtype=np.int64), deg)
    rank_in_row = np.arange(ts.indices.size, dtype=np.int64) - ts.indptr[src]
    to[ptr[:-1]] = np.arange(n)
    pos = ptr[src] + 1 + rank_in_row
    to[pos] = ts.indices
    if ts.cells is not None:
        offsets = ts.cells[ts.indices] - ts.cells[src]
        for k, (dr, dc) in enumerate(MOVES.values(), start=1):
            code[pos[(offsets[:, 0] == dr) & (offsets[:, 1] == dc)]] = k
    else:
        code[pos] = 1 + rank_in_row
    return ptr, to, code


def map_arena(spec: Spec, ts: TransitionSystem, start: int, gates: tuple[Gate, ...] = ()) -> Arena:
    """The game on a map: node ``(s, q)`` is ``s * n_q + q``; the robot answers with a move.

    Input letter ``i`` and the move to ``t`` (``t = s`` for "stay") read the DFA letter
    ``in_letter[i] | labels(t)``: the start cell's own label is not read before the first move.
    Map labels outside the formula are ignored; a label that is an input is refused.
    ``gates``: doors whose input is false while they are closed; a move from outside a closed
    gate into it is not on offer (the wall stops it), so the robot's answer is "stay" there.
    """
    for names in ts.label_sets:
        clash = sorted(set(names) & set(spec.inputs))
        if clash:
            raise SynthInputError(
                f"map label {clash[0]!r} is an input of the task",
                where="--map",
                expected="map labels among the robot's outputs (the environment sets inputs)",
            )
    delta = spec.dfa.delta.astype(np.int64)
    n_q, n_in = delta.shape[0], spec.num_inputs
    label_out = np.array([spec.output_of(names) for names in ts.label_sets], dtype=np.int64)
    out_of_state = label_out[ts.label_of]  # output letter emitted on entering each state
    ptr, to, code = move_codes(ts)
    m = np.diff(ptr)  # answers per state
    n_s = ts.num_states
    # step[q, i, s']: the DFA state after input i and entering s'.
    step = delta[:, spec.in_letter[:, None] | spec.out_letter[out_of_state][None, :]]
    # Edge layout: rows (s, q, i) row-major, each row lists s's answers in order. The entry of
    # answer k (global index into ``to``) for (q, i) sits at n_q*n_in*ptr[s] + (q*n_in+i)*m[s]
    # + (k - ptr[s]), so the CSR is written in place without a sort (as in the product planner).
    src = np.repeat(np.arange(n_s, dtype=np.int64), m)
    local = np.arange(to.size, dtype=np.int64) - ptr[src]
    qi = np.arange(n_q * n_in, dtype=np.int64)
    pos = (n_q * n_in * ptr[src])[:, None] + qi[None, :] * m[src][:, None] + local[:, None]
    vals = to[:, None] * n_q + step.reshape(n_q * n_in, n_s)[:, to].T  # (K, q*n_in + i)
    codes = np.repeat(code[:, None], n_q * n_in, axis=1)
    emits = np.repeat(out_of_state[to][:, None], n_q * n_in, axis=1)
    for gate in gates:
        # Entries (answer k, column q*n_in+i) whose move enters the closed gate from outside
        # become "stay": same successor, code and output as the row's own stay entry.
        inside = np.zeros(n_s, dtype=bool)
        inside[list(gate.states)] = True
        moves = np.flatnonzero(inside[to] & ~inside[src])
        closed = np.flatnonzero(((qi % n_in) >> gate.bit & 1) == 0)
        if moves.size and closed.size:
            stay = ptr[src[moves]]  # each row's stay answer comes first
            rows, cols = np.ix_(moves, closed)
            vals[rows, cols] = vals[stay][:, closed]
            codes[rows, cols] = 0
            emits[rows, cols] = emits[stay][:, closed]
    target = np.empty(to.size * n_q * n_in, dtype=np.int64)
    target[pos.reshape(-1)] = vals.reshape(-1)
    choice = np.empty_like(target)
    choice[pos.reshape(-1)] = codes.reshape(-1)
    emitted = np.empty_like(target)
    emitted[pos.reshape(-1)] = emits.reshape(-1)
    row_len = np.repeat(m, n_q * n_in)
    indptr = np.zeros(n_s * n_q * n_in + 1, dtype=np.int64)
    np.cumsum(row_len, out=indptr[1:])
    goal_q = np.zeros(n_q, dtype=bool)
    goal_q[list(spec.dfa.accepting)] = True
    return Arena(
        n_in=n_in,
        indptr=indptr,
        target=target,
        choice=choice,
        emitted=emitted,
        goal=np.tile(goal_q, n_s),
        cell=np.repeat(np.arange(n_s, dtype=np.int64), n_q),
        dfa=np.tile(np.arange(n_q, dtype=np.int64), n_s),
        initial=start * n_q + spec.dfa.initial,
        ts=ts,
    )


@dataclass(frozen=True, eq=False)
class Solution:
    """The robot's attractor of the goal nodes, with ranks.

    ``rank_env[e]`` = the fewest rounds in which the robot can force a goal node from ``e``
    (0 on goals, -1 outside the attractor); ``rank_robot[r]`` the same for robot node ``r``
    (1 + the least rank among its successors, -1 when no successor is in the attractor).
    """

    arena: Arena
    rank_env: Int64s
    rank_robot: Int64s

    @property
    def realizable(self) -> bool:
        return bool(self.rank_env[self.arena.initial] >= 0)

    @property
    def winning(self) -> Bools:
        out: Bools = self.rank_env >= 0
        return out

    def robot_choice(self, nodes: Int64s) -> Int64s:
        """The robot's answer edge for each robot node (in the attractor): among the edges to a
        successor of the least rank, the one with the least choice code (output letter, or
        stay < N < S < W < E). Goal nodes answer with their least choice (the empty output /
        stay), which keeps the play in the goal (the accepting sink absorbs). On a grouped
        arena the choice is made once per group and placed in each node's row."""
        a = self.arena
        nodes = np.asarray(nodes, dtype=np.int64)
        g = a.groups
        if g is None:
            return self._choose(a.indptr, a.target, a.choice, nodes, nodes)
        group = g.of_row[nodes]
        ids, first, inverse = np.unique(group, return_index=True, return_inverse=True)
        picked = self._choose(g.ptr, g.target, g.choice, ids, nodes[first])
        out: Int64s = a.indptr[nodes] + (picked[inverse.reshape(-1)] - g.ptr[group])
        return out

    def answers(self, nodes: Int64s) -> tuple[Int64s, Int64s, Int64s]:
        """``(target, emitted, choice)`` of :meth:`robot_choice`'s edge for each node, read
        from the groups on a grouped arena (its per-node edges never built)."""
        a = self.arena
        nodes = np.asarray(nodes, dtype=np.int64)
        g = a.groups
        if g is None:
            edges = self.robot_choice(nodes)
            return a.target[edges], a.emitted[edges], a.choice[edges]
        group = g.of_row[nodes]
        ids, first, inverse = np.unique(group, return_index=True, return_inverse=True)
        picked = self._choose(g.ptr, g.target, g.choice, ids, nodes[first])[inverse.reshape(-1)]
        choice = g.choice[picked]
        return g.target[picked], choice, choice

    def _choose(
        self, ptr: Int64s, target: Int64s, choice: Int64s, rows: Int64s, nodes: Int64s
    ) -> Int64s:
        """:meth:`robot_choice` on the rows of a CSR (robot node rows, or groups), ``nodes[j]``
        a robot node with row ``rows[j]``'s edges: the entry picked for each row."""
        edges, owner = _gather(ptr, rows)
        if edges.size <= SMALL_GAME:  # few edges to scan: numpy's per-call cost dominates
            return self._choose_small(target, choice, rows, nodes, edges, owner)
        a = self.arena
        goal = a.goal[nodes // a.n_in]
        want = self.rank_robot[nodes][owner] - 1
        hit = goal[owner] | (self.rank_env[target[edges]] == want)
        idx = np.flatnonzero(hit)
        # least choice per node: sort the hits by (node, choice) and keep each node's first
        order = idx[np.lexsort((choice[edges[idx]], owner[idx]))]
        rows_hit, first = np.unique(owner[order], return_index=True)
        if rows_hit.size != rows.size:
            raise ValueError("robot_choice asked for a robot node outside the attractor")
        out: Int64s = edges[order[first]]
        return out

    def _choose_small(
        self,
        target: Int64s,
        choice_of: Int64s,
        rows: Int64s,
        nodes: Int64s,
        edges: Int64s,
        owner: Int64s,
    ) -> Int64s:
        """:meth:`_choose` over a few gathered edges (``edges``, each of row ``owner``): a
        Python pass (only the gathered edges are converted, never the whole arena)."""
        a = self.arena
        rank_of_target = self.rank_env[target[edges]].tolist()
        choice = choice_of[edges].tolist()
        want = (self.rank_robot[nodes] - 1).tolist()
        goal = a.goal[nodes // a.n_in].tolist()
        best: list[tuple[int, int] | None] = [None] * rows.size
        for j, (k, o) in enumerate(zip(edges.tolist(), owner.tolist(), strict=True)):
            if goal[o] or rank_of_target[j] == want[o]:
                cand = (choice[j], k)
                cur = best[o]
                if cur is None or cand < cur:
                    best[o] = cand
        if any(x is None for x in best):
            raise ValueError("robot_choice asked for a robot node outside the attractor")
        return np.array([x[1] for x in best if x is not None], dtype=np.int64)

    def environment_choice(self, nodes: Int64s) -> Int64s:
        """The environment's trap letter for each node outside the attractor: the least letter
        whose robot node has no successor in the attractor."""
        a = self.arena
        nodes = np.asarray(nodes, dtype=np.int64)
        losing = self.rank_robot[nodes[:, None] * a.n_in + np.arange(a.n_in)[None, :]] < 0
        if not np.all(losing.any(axis=1)):
            raise ValueError("environment_choice asked for a node inside the attractor")
        out: Int64s = np.argmax(losing, axis=1).astype(np.int64)
        return out


def _gather(indptr: Int64s, rows: Int64s) -> tuple[Int64s, Int64s]:
    """The concatenated CSR slices of ``rows`` and, per entry, its position in ``rows``."""
    starts = indptr[rows]
    lens = indptr[rows + 1] - starts
    owner = np.repeat(np.arange(rows.size, dtype=np.int64), lens)
    offsets = np.arange(int(lens.sum()), dtype=np.int64) - np.repeat(np.cumsum(lens) - lens, lens)
    return starts[owner] + offsets, owner


def solve(arena: Arena) -> Solution:
    """The robot's attractor by backward breadth-first layers (linear in the edges).

    Layer k holds the environment nodes of rank k. Every robot node with an edge into layer k
    and no rank yet gets rank k + 1 (its least successor rank is k); each such node lowers its
    parent's count of letters still unanswered, and parents whose count reaches zero form layer
    k + 1. Each layer is a handful of numpy operations over its predecessor edges. A grouped
    arena is solved on its groups (a group's robot nodes have its edges, so its rank; a
    parent waits for its groups, not its letters) and the ranks are copied to the nodes.
    """
    a = arena
    g = a.groups
    if g is None:
        rank_env, rank_robot = _layers(
            a, a.indptr, a.target, np.full(a.n_env, a.n_in, dtype=np.int64)
        )
    else:
        nonempty = np.flatnonzero(g.ptr[1:] > g.ptr[:-1])
        unanswered = np.bincount(nonempty // a.n_in, minlength=a.n_env).astype(np.int64)
        rank_env, rank_group = _layers(a, g.ptr, g.target, unanswered)
        rank_robot = rank_group[g.of_row]
    _frozen(rank_env)
    _frozen(rank_robot)
    return Solution(arena=a, rank_env=rank_env, rank_robot=rank_robot)


def _layers(a: Arena, ptr: Int64s, target: Int64s, unanswered: Int64s) -> tuple[Int64s, Int64s]:
    """The layers of :func:`solve` over the rows of the CSR ``ptr``/``target`` (row ``r``
    belongs to environment node ``r // n_in``; node ``e`` is won once ``unanswered[e]`` of
    its rows are): the ranks of the nodes and of the rows."""
    n_in, n_rows = a.n_in, ptr.size - 1
    if target.size <= SMALL_GAME:
        return _layers_small(a, ptr, target, unanswered)
    # Reverse CSR: for each environment node, the rows with an edge into it.
    row_of_edge = np.repeat(np.arange(n_rows, dtype=np.int64), np.diff(ptr))
    # Narrow keys sort by radix (linear); the order within a target does not matter.
    keys = target.astype(np.int16) if a.n_env <= 1 << 15 else target
    order = np.argsort(keys, kind="stable")
    rev_src = row_of_edge[order]
    rev_ptr = np.zeros(a.n_env + 1, dtype=np.int64)
    np.cumsum(np.bincount(target, minlength=a.n_env), out=rev_ptr[1:])
    rank_env = np.full(a.n_env, -1, dtype=np.int64)
    rank_row = np.full(n_rows, -1, dtype=np.int64)
    unanswered = unanswered.copy()
    layer = np.flatnonzero(a.goal).astype(np.int64)
    rank_env[layer] = 0
    k = 0
    while layer.size:
        edges, _ = _gather(rev_ptr, layer)
        if 8 * edges.size >= n_rows:  # a wide layer: mark instead of sorting
            mark = np.zeros(n_rows, dtype=bool)
            mark[rev_src[edges]] = True
            preds = np.flatnonzero(mark & (rank_row < 0))
        else:
            preds = np.unique(rev_src[edges])
            preds = preds[rank_row[preds] < 0]
        rank_row[preds] = k + 1
        # preds are sorted, so their parents come in runs: count the runs, no sort
        owners = preds // n_in
        starts = np.flatnonzero(np.concatenate([[owners.size > 0], owners[1:] != owners[:-1]]))
        parents = owners[starts]
        counts = np.diff(np.append(starts, owners.size))
        open_ = rank_env[parents] < 0
        parents, counts = parents[open_], counts[open_]
        unanswered[parents] -= counts
        layer = parents[unanswered[parents] == 0]
        rank_env[layer] = k + 1
        k += 1
    return rank_env, rank_row


# Games with at most this many edges (and choices among at most this many robot nodes) are
# solved in plain Python: below it numpy's per-call cost is most of the time.
SMALL_GAME = 256


def ranks(
    n_env: int, n_in: int, n_rows: int, preds_of: list[list[int]], goal: list[bool], need: list[int]
) -> tuple[list[int], list[int]]:
    """The attractor's ranks in plain Python (:func:`solve`'s layers: each layer's new nodes
    sorted) over ``n_rows`` rows (row ``r`` belongs to node ``r // n_in``; node ``e`` is won
    once ``need[e]`` of its rows are; ``preds_of[t]``: the rows with an edge to node ``t``):
    the ranks of the nodes and of the rows."""
    rank_env = [-1] * n_env
    rank_row = [-1] * n_rows
    unanswered = list(need)
    layer = [e for e in range(n_env) if goal[e]]
    for e in layer:
        rank_env[e] = 0
    k = 0
    while layer:
        nxt = []
        for t in layer:
            for r in preds_of[t]:
                if rank_row[r] < 0:
                    rank_row[r] = k + 1
                    e = r // n_in
                    if rank_env[e] < 0:
                        unanswered[e] -= 1
                        if unanswered[e] == 0:
                            nxt.append(e)
        layer = sorted(nxt)
        for e in layer:
            rank_env[e] = k + 1
        k += 1
    return rank_env, rank_row


def _layers_small(
    a: Arena, ptr_arr: Int64s, target_arr: Int64s, unanswered_arr: Int64s
) -> tuple[Int64s, Int64s]:
    """:func:`_layers` with lists: the same layers, so the same ranks."""
    n_in, n_rows = a.n_in, ptr_arr.size - 1
    indptr, target = ptr_arr.tolist(), target_arr.tolist()
    unanswered = unanswered_arr.tolist()
    preds_of: list[list[int]] = [[] for _ in range(a.n_env)]
    for r in range(n_rows):
        for k in range(indptr[r], indptr[r + 1]):
            preds_of[target[k]].append(r)
    goal = a.goal.tolist()
    rank_env, rank_robot = ranks(a.n_env, n_in, n_rows, preds_of, goal, unanswered)
    return np.array(rank_env, dtype=np.int64), np.array(rank_robot, dtype=np.int64)
