"""Small games end to end in plain Python: the numpy path's arena, ranks and machines, exactly.

Below a few hundred edges numpy's per-call cost (tens of microseconds for every ``unique``,
``lexsort`` or fancy index) is most of the time of a synthesis call, so a small free game is
built, solved, extracted and minimised with lists, and only the records it returns are
turned into arrays. Every step mirrors its numpy twin (same layers, same tie-breaks, same
numbering); ``tests/agents/synth`` checks the two paths give identical results.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tlswarm.agents.synth.counter import Moore, Tc
from tlswarm.agents.synth.game import Arena, Solution, free_edges_lists
from tlswarm.agents.synth.mealy import Mealy
from tlswarm.agents.synth.spec import Spec

Rows = list[list[int]]

# Free games with at most this many local-table cells plus robot nodes go through here: the
# measured crossover with the numpy path (benchmarks/bench_synth.py's families) is between
# about 1000 (numpy 1.5x slower) and 9000 (numpy 1.6x faster).
SMALL_PIPELINE = 2048


def _ints(values: Sequence[int] | Rows) -> np.ndarray:
    arr = np.array(values, dtype=np.int64)
    arr.setflags(write=False)
    return arr


def ranks(
    n_env: int, n_in: int, indptr: list[int], target: list[int], goal: list[bool]
) -> tuple[list[int], list[int]]:
    """The attractor's ranks (``game.solve``'s layers: each layer's new nodes sorted)."""
    preds_of: list[list[int]] = [[] for _ in range(n_env)]
    for r in range(n_env * n_in):
        for k in range(indptr[r], indptr[r + 1]):
            preds_of[target[k]].append(r)
    rank_env = [-1] * n_env
    rank_robot = [-1] * (n_env * n_in)
    unanswered = [n_in] * n_env
    layer = [e for e in range(n_env) if goal[e]]
    for e in layer:
        rank_env[e] = 0
    k = 0
    while layer:
        nxt = []
        for t in layer:
            for r in preds_of[t]:
                if rank_robot[r] < 0:
                    rank_robot[r] = k + 1
                    e = r // n_in
                    if rank_env[e] < 0:
                        unanswered[e] -= 1
                        if unanswered[e] == 0:
                            nxt.append(e)
        layer = sorted(nxt)
        for e in layer:
            rank_env[e] = k + 1
        k += 1
    return rank_env, rank_robot


def refine_lists(signature: Sequence[Sequence[int]], succ: Rows) -> list[int]:
    """``mealy.refine``'s coarsest stable partition (blocks by first appearance)."""
    ids: dict[tuple[int, ...], int] = {}
    block = [ids.setdefault(tuple(row), len(ids)) for row in signature]
    count = len(ids)
    while True:
        ids = {}
        block = [
            ids.setdefault((block[q], *[block[t] if t >= 0 else -1 for t in row]), len(ids))
            for q, row in enumerate(succ)
        ]
        if len(ids) == count:
            return block
        count = len(ids)


def quotient_lists(
    block: list[int], initial: int, succ: Rows, *tables: list[Any]
) -> tuple[Rows, list[list[Any]]]:
    """``mealy.quotient``: blocks numbered breadth-first from the initial one, each block's
    rows copied from its first state."""
    rep: dict[int, int] = {}
    for s, b in enumerate(block):
        rep.setdefault(b, s)
    bsucc = {b: [block[t] if t >= 0 else -1 for t in succ[s]] for b, s in rep.items()}
    start = block[initial]
    order = [start]
    seen = {start}
    for b in order:  # grows while walked
        for t in bsucc[b]:
            if t >= 0 and t not in seen:
                seen.add(t)
                order.append(t)
    renumber = {b: j for j, b in enumerate(order)}
    new_succ = [[renumber[t] if t >= 0 else -1 for t in bsucc[b]] for b in order]
    return new_succ, [[t[rep[b]] for b in order] for t in tables]


def _mealy(
    spec: Spec,
    n_in: int,
    indptr: list[int],
    target: list[int],
    choice: list[int],
    goal: list[bool],
    rank_env: list[int],
    rank_robot: list[int],
    initial: int,
    minimal: bool,
) -> Mealy:
    """``mealy.extract`` (then ``Mealy.minimize``) on a free arena's lists."""
    seen = {initial}
    layer = [initial]
    order: list[int] = []
    picks: Rows = []
    while layer:
        new: set[int] = set()
        for e in layer:
            g = goal[e]
            row = []
            for r in range(e * n_in, e * n_in + n_in):
                want = rank_robot[r] - 1
                best, best_choice = -1, 0
                for k in range(indptr[r], indptr[r + 1]):
                    # the least choice among edges to a least-rank successor, then the
                    # least edge (robot_choice's tie-break)
                    if (g or rank_env[target[k]] == want) and (best < 0 or choice[k] < best_choice):
                        best, best_choice = k, choice[k]
                if best < 0:
                    raise ValueError("robot_choice asked for a robot node outside the attractor")
                row.append(best)
                t = target[best]
                if t not in seen:
                    new.add(t)
            picks.append(row)
        order.extend(layer)
        layer = sorted(new)
        seen.update(new)
    remap = {e: m for m, e in enumerate(order)}
    nxt = [[remap[target[k]] for k in row] for row in picks]
    out = [[choice[k] for k in row] for row in picks]
    if minimal:
        nxt, (out,) = quotient_lists(refine_lists(out, nxt), 0, nxt, out)
    return Mealy.trusted(
        inputs=spec.inputs,
        outputs=spec.outputs,
        next=_ints(nxt),
        output=_ints(out),
        move=None,
        steps=rank_env[initial],
    )


def _counter(
    spec: Spec,
    n_in: int,
    indptr: list[int],
    target: list[int],
    rank_robot: list[int],
    initial: int,
    minimal: bool,
) -> tuple[Moore, Tc]:
    """``counter.extract`` (then ``Moore.minimize`` and ``Moore.tc``) on a free arena's lists:
    the environment's least trap letter per node, every output letter's successor replayed."""
    seen = {initial}
    layer = [initial]
    order: list[int] = []
    lam: list[int] = []
    while layer:
        new: set[int] = set()
        for e in layer:
            base = e * n_in
            i = next((i for i in range(n_in) if rank_robot[base + i] < 0), -1)
            if i < 0:
                raise ValueError("environment_choice asked for a node inside the attractor")
            lam.append(i)
            for k in range(indptr[base + i], indptr[base + i + 1]):
                if target[k] not in seen:
                    new.add(target[k])
        order.extend(layer)
        layer = sorted(new)
        seen.update(new)
    remap = {e: m for m, e in enumerate(order)}
    # every output letter answers: the successor of (state, letter | output) from the DFA's
    # local table of the state (the cell of the letter's bits the state reads)
    index = {p: b for b, p in enumerate(spec.dfa.propositions)}
    in_bits = [index[p] for p in spec.inputs]
    out_bits = [index[p] for p in spec.outputs]
    n_out = spec.num_outputs
    nxt: Rows = []
    for e, i in zip(order, lam, strict=True):
        support = spec.tables.supports[e]
        row = spec.tables.rows[e].tolist()
        pos = _positions(support)
        cin = sum(pos[b] for j, b in enumerate(in_bits) if i >> j & 1 and b in pos)
        outs = _output_cells(support, tuple(out_bits), n_out)
        nxt.append([remap[row[cin | c]] for c in outs])
    read = [list(range(n_out)) for _ in order]
    if minimal:
        sig = [[lam[m], *read[m]] for m in range(len(order))]
        nxt, (lam, read) = quotient_lists(refine_lists(sig, nxt), 0, nxt, lam, read)
    n = len(lam)
    moore = Moore.trusted(
        inputs=spec.inputs,
        outputs=spec.outputs,
        on_map=False,
        letter=_ints(lam),
        next=_ints(nxt),
        read=_ints(read),
    )
    # Tc: every answer is on offer (no walls without a map), row-major
    tc = Tc(
        inputs=spec.inputs,
        outputs=spec.outputs,
        on_map=False,
        label=moore.letter,
        indptr=_ints(list(range(0, n * n_out + 1, n_out))),
        to=_ints([t for row in nxt for t in row]),
        answer=_ints(list(range(n_out)) * n),
        read=_ints([o for row in read for o in row]),
    )
    return moore, tc


def _positions(support: int) -> dict[int, int]:
    """DFA bit -> its bit in a local cell index of a state reading ``support``."""
    bits = [b for b in range(support.bit_length()) if support >> b & 1]
    return {b: 1 << j for j, b in enumerate(bits)}


_OUT_CELLS: dict[tuple[int, tuple[int, ...], int], list[int]] = {}


def _output_cells(support: int, out_bits: tuple[int, ...], n_out: int) -> list[int]:
    """For every output letter, its part of the local cell index of a ``support`` state."""
    key = (support, out_bits, n_out)
    got = _OUT_CELLS.get(key)
    if got is None:
        pos = _positions(support)
        weights = [pos.get(b, 0) for b in out_bits]
        got = [0] * n_out
        for o in range(1, n_out):
            low = o & -o
            got[o] = got[o ^ low] | weights[low.bit_length() - 1]
        if len(_OUT_CELLS) > 4096:
            _OUT_CELLS.clear()
        _OUT_CELLS[key] = got
    return got


def solve_free(
    spec: Spec, minimal: bool
) -> tuple[Arena, Solution, Mealy | None, Moore | None, Tc | None]:
    """The free game of ``spec`` solved and its winner's machine, all in lists."""
    n_q, n_in = spec.dfa.num_states, spec.num_inputs
    target, choice, indptr = free_edges_lists(spec)
    accepting = spec.dfa.accepting
    goal = [q in accepting for q in range(n_q)]
    rank_env, rank_robot = ranks(n_q, n_in, indptr, target, goal)
    initial = spec.dfa.initial
    arena = Arena.trusted(
        n_in=n_in,
        indptr=_ints(indptr),
        target=_ints(target),
        choice=_ints(choice),
        goal=np.array(goal, dtype=bool),
        initial=initial,
        answers=spec.in_letter[:, None] | spec.out_letter[None, :],
        delta=spec.dfa.delta,
    )
    solution = Solution(arena=arena, rank_env=_ints(rank_env), rank_robot=_ints(rank_robot))
    if rank_env[initial] >= 0:
        m = _mealy(spec, n_in, indptr, target, choice, goal, rank_env, rank_robot, initial, minimal)
        return arena, solution, m, None, None
    c, tc = _counter(spec, n_in, indptr, target, rank_robot, initial, minimal)
    return arena, solution, None, c, tc
