"""Small games end to end in plain Python: the numpy path's arena, ranks and machines, exactly.

Below a couple of thousand local-table cells numpy's per-call cost (microseconds to tens of
microseconds for every ``unique``, ``lexsort`` or fancy index) is most of the time of a
synthesis call, so a small free game is built, solved, extracted and minimised with lists on
its letter classes, and only the records it returns are turned into arrays. Every step
mirrors its numpy twin (same layers, same tie-breaks, same numbering);
``tests/agents/synth/test_small.py`` checks the two paths give identical results.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import accumulate
from typing import Any

import numpy as np
import numpy.typing as npt

from tlswarm.agents.synth.counter import Moore, Tc
from tlswarm.agents.synth.free import free_groups_lists
from tlswarm.agents.synth.game import Arena, Groups, Solution, ranks
from tlswarm.agents.synth.mealy import Mealy
from tlswarm.agents.synth.spec import Spec

Rows = list[list[int]]
Int64s = npt.NDArray[np.int64]

# Free games with at most this many local-table cells plus robot nodes go through here: the
# measured crossover with the numpy path (benchmarks/bench_synth.py's families) is between
# about 1000 (numpy 2.5x slower) and 9000 (numpy 2x faster).
SMALL_PIPELINE = 2048


def _ints(values: Sequence[int] | Rows) -> Int64s:
    """A read-only int64 array of a list (or a list of rows)."""
    arr: Int64s = np.array(values, dtype=np.int64)
    arr.setflags(write=False)
    return arr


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
    spec: Spec, game: _Game, rank_env: list[int], rank_group: list[int], minimal: bool
) -> Mealy:
    """``mealy.extract`` (then ``Mealy.minimize``) on a free game's group lists: each
    group's answer chosen once (the least output letter among its edges to a successor of
    the least rank; any edge on a goal), shared by the letters of the group."""
    n_in, ptr, target, choice, reads = game.n_in, game.ptr, game.target, game.choice, game.reads

    def pick(g: int, on_goal: bool) -> tuple[int, int]:
        want = rank_group[g] - 1
        best = -1
        for k in range(ptr[g], ptr[g + 1]):
            # edges are in successor order with distinct successors: the first hit with a
            # smaller output letter wins (robot_choice's tie-break)
            if (on_goal or rank_env[target[k]] == want) and (best < 0 or choice[k] < choice[best]):
                best = k
        if best < 0:
            raise ValueError("robot_choice asked for a robot node outside the attractor")
        return target[best], choice[best]

    cells_of: dict[int, list[int]] = {}  # reads -> each letter's input cell
    initial = game.initial
    seen = {initial}
    layer = [initial]
    order: list[int] = []
    nxt: Rows = []
    out: Rows = []
    while layer:
        new: set[int] = set()
        for e in layer:
            on_goal, base, a_e = game.goal[e], e * n_in, reads[e]
            cells = cells_of.get(a_e)
            if cells is None:
                cells = cells_of[a_e] = [i & a_e for i in range(n_in)]
            # one answer per group, shared by its letters
            answer = {c: pick(base + c, on_goal) for c in dict.fromkeys(cells)}
            for t, _ in answer.values():
                if t not in seen:
                    new.add(t)
            nxt.append([answer[c][0] for c in cells])
            out.append([answer[c][1] for c in cells])
        order.extend(layer)
        layer = sorted(new)
        seen.update(new)
    remap = {e: m for m, e in enumerate(order)}
    nxt = [[remap[t] for t in row] for row in nxt]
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


def _counter(spec: Spec, game: _Game, rank_group: list[int], minimal: bool) -> tuple[Moore, Tc]:
    """``counter.extract`` (then ``Moore.minimize`` and ``Moore.tc``) on a free game's group
    lists: the environment's least trap letter per node, every output letter's successor
    replayed from the DFA's local tables."""
    n_in, ptr, target, reads = game.n_in, game.ptr, game.target, game.reads
    initial = game.initial
    seen = {initial}
    layer = [initial]
    order: list[int] = []
    lam: list[int] = []
    while layer:
        new: set[int] = set()
        for e in layer:
            base, a_e = e * n_in, reads[e]
            i = next((i for i in range(n_in) if rank_group[base + (i & a_e)] < 0), -1)
            if i < 0:
                raise ValueError("environment_choice asked for a node inside the attractor")
            lam.append(i)
            g = base + (i & a_e)
            for k in range(ptr[g], ptr[g + 1]):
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


@dataclass(frozen=True)
class _Game:
    """A free game's letter-class CSR as lists: group ``g = q * n_in + i_c`` has the edges
    ``ptr[g]..ptr[g+1]`` (``target``, ``choice``); state ``q`` reads the input bits
    ``reads[q]``."""

    n_in: int
    ptr: list[int]
    target: list[int]
    choice: list[int]
    reads: list[int]
    goal: list[bool]
    initial: int


def solve_free(
    spec: Spec, minimal: bool
) -> tuple[Arena, Solution, Mealy | None, Moore | None, Tc | None]:
    """The free game of ``spec`` solved and its winner's machine, all in lists, on the
    letter classes (as the numpy path: a robot node's edges are its group's)."""
    n_q, n_in = spec.dfa.num_states, spec.num_inputs
    target: list[int] = []
    choice: list[int] = []
    reads: list[int] = []
    need: list[int] = []  # groups per state: a state is won once all are
    group_lens: list[int] = []  # edges per group id q * n_in + i_c (0: no such group)
    row_lens: list[int] = []  # edges per robot node
    of_row: list[int] = []
    preds_of: Rows = [[] for _ in range(n_q)]
    letters = range(n_in)
    for q, (a_q, edges) in enumerate(free_groups_lists(spec)):
        base = q * n_in
        lens = [0] * n_in
        for i_c, (t_list, o_list) in edges.items():  # in increasing i_c: group id order
            lens[i_c] = len(t_list)
            target += t_list
            choice += o_list
            for t in t_list:
                preds_of[t].append(base + i_c)
        group_lens += lens
        reads.append(a_q)
        need.append(len(edges))
        cells = [i & a_q for i in letters]
        of_row += [base + c for c in cells]
        row_lens += [lens[c] for c in cells]
    ptr = [0, *accumulate(group_lens)]
    accepting = spec.dfa.accepting
    goal = [q in accepting for q in range(n_q)]
    rank_env, rank_group = ranks(n_q, n_in, n_q * n_in, preds_of, goal, need)
    initial = spec.dfa.initial
    arena = Arena.grouped(
        n_in=n_in,
        indptr=_ints([0, *accumulate(row_lens)]),
        groups=Groups(
            of_row=_ints(of_row), ptr=_ints(ptr), target=_ints(target), choice=_ints(choice)
        ),
        goal=np.array(goal, dtype=bool),
        initial=initial,
        answers=spec.in_letter[:, None] | spec.out_letter[None, :],
        delta=spec.dfa.delta,
    )
    solution = Solution(
        arena=arena, rank_env=_ints(rank_env), rank_robot=_ints([rank_group[g] for g in of_row])
    )
    game = _Game(
        n_in=n_in, ptr=ptr, target=target, choice=choice, reads=reads, goal=goal, initial=initial
    )
    if rank_env[initial] >= 0:
        return arena, solution, _mealy(spec, game, rank_env, rank_group, minimal), None, None
    c, tc = _counter(spec, game, rank_group, minimal)
    return arena, solution, None, c, tc
