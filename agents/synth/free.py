"""The free game's arena (no map) from the DFA's local tables: letter classes, built with
numpy or, for small games, in plain Python."""

from __future__ import annotations

from functools import lru_cache
from operator import add
from typing import Any

import numpy as np
import numpy.typing as npt

from tlswarm.agents.synth import game
from tlswarm.agents.synth.game import Arena, Groups
from tlswarm.agents.synth.spec import Spec, spread

Int64s = npt.NDArray[np.int64]
Ints = npt.NDArray[np.integer[Any]]


def _project(letters: Int64s, bits: list[int]) -> Int64s:
    """Each DFA letter read over a sub-alphabet: bit ``j`` of the result is DFA bit ``bits[j]``.

    One gather per byte of the letter (a 256-entry table of each byte's projection) rather
    than one pass per bit.
    """
    top = max(bits, default=-1) + 1
    out = np.zeros_like(letters)
    for low in range(0, top, 8):
        table = np.zeros(256, dtype=np.int64)
        byte = np.arange(256, dtype=np.int64)
        for j, b in enumerate(bits):
            if low <= b < low + 8:
                table |= (byte >> (b - low) & 1) << j
        out |= table[(letters >> low) & 255]
    return out


def _weigh(letters: Int64s, weights: dict[int, int], dtype: type[np.integer[Any]]) -> Ints:
    """Each DFA letter's sum of ``weights[b]`` over its set bits ``b`` (as ``dtype``): one
    gather per byte of the letter (a 256-entry table of each byte's sum), into buffers
    reused across the bytes (fresh large temporaries cost page faults)."""
    top = max(weights, default=-1) + 1
    out: Ints = np.zeros(letters.shape, dtype=dtype)
    part = np.empty(letters.shape, dtype=np.int64)
    got: Ints = np.empty(letters.shape, dtype=dtype)
    byte = np.arange(256, dtype=np.int64)
    for low in range(0, top, 8):
        table = np.zeros(256, dtype=np.int64)
        for b, w in weights.items():
            if low <= b < low + 8:
                table += (byte >> (b - low) & 1) * w
        np.right_shift(letters, low, out=part)
        np.bitwise_and(part, 255, out=part)
        np.take(table.astype(dtype), part, out=got, mode="clip")  # unbuffered
        out += got
    return out


# Bounded: a support of 16 propositions holds 65536 letters (512 KiB); one game reads at most
# one support per DFA state (256 for the conjunction k=8 benchmark row).
@lru_cache(maxsize=1024)
def _cells(support: int) -> Int64s:
    """The DFA letters over the bits of ``support``, in increasing order (a local table's cells)."""
    out = spread([b for b in range(support.bit_length()) if support >> b & 1])
    out.setflags(write=False)
    return out


def key_dtype(bits: int) -> type[np.integer[Any]]:
    """The integer type of :func:`free_arena`'s cell keys of ``bits`` field bits."""
    return np.uint32 if bits <= 32 else np.int64


def free_arena(spec: Spec) -> Arena:
    """The game without a map: nodes are DFA states, the robot answers any output letter.

    Node ``q``, input letter ``i``, answer ``o`` lead to ``delta[q, in_letter[i] | out_letter[o]]``.
    Answers with the same successor are one edge (the game only sees successors), labelled
    with the least such output letter; edges of a robot node are in successor order. The full
    answer table stays recoverable from ``answers`` (the counter-strategy needs every answer).

    Built from the DFA's local tables (``spec.tables``), never from its 2**k columns: state
    ``q`` reads only its support, so its letters fall into one class per local cell, and the
    cell's own letter, split into an input part ``i_c`` and an output part ``o_c``, stands for
    all of them. Every input letter ``i`` with ``i & a_q == i_c`` (``a_q`` = the inputs ``q``
    reads) may answer the cell, and ``o_c`` is the least output letter that reaches it (any
    other agrees with ``o_c`` on the support and only adds bits). So the edges of robot node
    ``(q, i)`` are those of the group ``(q, i & a_q)``: the distinct successors over that
    group's cells, each with its least ``o_c``. One sort of the cells; the dense letter table
    is never read.
    """
    tables = spec.tables
    n_q, n_in, n_out = spec.dfa.num_states, spec.num_inputs, spec.num_outputs
    index = {p: b for b, p in enumerate(spec.dfa.propositions)}
    in_bits = [index[p] for p in spec.inputs]
    out_bits = [index[p] for p in spec.outputs]
    if sum(r.size for r in tables.rows) + n_q * n_in <= game.SMALL_GAME:
        target, choice, indptr = _free_edges_small(spec)
        return _free(spec, indptr, target, choice)
    supports = np.array(tables.supports, dtype=np.int64)
    sizes = np.fromiter((r.size for r in tables.rows), dtype=np.int64, count=n_q)
    letters = np.concatenate([_cells(s) for s in tables.supports])
    # key = (group, successor, output) with group = q * n_in + i_c, as bit fields: one sort
    # puts each group's successors in order, each with its least output letter first. A
    # letter's input and output fields add up bit by bit, so both come from one weighted
    # projection; the narrowest integer that holds the fields halves the sort's traffic, and
    # the fields come back out by shifts and masks (no division).
    ob, ib, qb = len(out_bits), len(in_bits), (n_q - 1).bit_length()
    dtype = key_dtype(qb + ib + qb + ob)
    weights = {b: 1 << (j + qb + ob) for j, b in enumerate(in_bits)}
    weights.update({b: 1 << j for j, b in enumerate(out_bits)})
    key = _weigh(letters, weights, dtype)
    key += np.repeat((np.arange(n_q, dtype=np.int64) << (ib + qb + ob)).astype(dtype), sizes)
    succ: Ints = np.concatenate(tables.rows, dtype=dtype, casting="unsafe")  # states: >= 0
    succ <<= ob
    key += succ
    key.sort()
    head = key >> ob
    first = np.ones(head.size, dtype=bool)
    first[1:] = head[1:] != head[:-1]
    head_first = head[first].astype(np.int64)
    group_target = head_first & ((1 << qb) - 1)
    group_choice = (key[first] & (n_out - 1)).astype(np.int64)
    group_ptr = np.zeros(n_q * n_in + 1, dtype=np.int64)
    np.cumsum(np.bincount(head_first >> qb, minlength=n_q * n_in), out=group_ptr[1:])
    reads = _project(supports, in_bits)  # a_q: the input bits state q reads
    group_of_row = (
        np.arange(n_q, dtype=np.int64)[:, None] * n_in
        + (np.arange(n_in, dtype=np.int64)[None, :] & reads[:, None])
    ).reshape(-1)
    indptr = np.zeros(n_q * n_in + 1, dtype=np.int64)
    np.cumsum(group_ptr[group_of_row + 1] - group_ptr[group_of_row], out=indptr[1:])
    goal = np.zeros(n_q, dtype=bool)
    goal[list(spec.dfa.accepting)] = True
    return Arena.grouped(
        n_in=n_in,
        indptr=indptr,
        groups=Groups(of_row=group_of_row, ptr=group_ptr, target=group_target, choice=group_choice),
        goal=goal,
        initial=spec.dfa.initial,
        answers=spec.in_letter[:, None] | spec.out_letter[None, :],
        delta=spec.dfa.delta,
    )


@lru_cache(maxsize=4096)
def _cell_keys(
    support: int, in_bits: tuple[int, ...], out_bits: tuple[int, ...]
) -> tuple[int, tuple[int, ...], tuple[int, ...]]:
    """A local table's cells in decreasing cell order: each cell's input letter shifted past
    any successor (``i_c << 32``) and its output letter ``o_c``; and the input bits the
    support reads. Plain Python (a cold call costs microseconds, not numpy's tens)."""
    bits = [b for b in range(support.bit_length()) if support >> b & 1]
    in_pos = {b: j for j, b in enumerate(in_bits)}
    out_pos = {b: j for j, b in enumerate(out_bits)}
    weight = [(1 << in_pos[b], 0) if b in in_pos else (0, 1 << out_pos[b]) for b in bits]
    keys, outs = [], []
    for c in range((1 << len(bits)) - 1, -1, -1):
        i_c = o_c = 0
        for j, (wi, wo) in enumerate(weight):
            if c >> j & 1:
                i_c |= wi
                o_c |= wo
        keys.append(i_c << 32)
        outs.append(o_c)
    return sum(wi for wi, _ in weight), tuple(keys), tuple(outs)


FreeGroups = list[tuple[int, dict[int, tuple[list[int], list[int]]]]]


def free_groups_lists(spec: Spec) -> FreeGroups:
    """Per DFA state: the input bits it reads, and for each of its input cells ``i_c`` (in
    increasing order) the group's edges ``(successors, least output letters)`` in successor
    order, from the local tables in plain Python."""
    index = {p: b for b, p in enumerate(spec.dfa.propositions)}
    in_bits = tuple(index[p] for p in spec.inputs)
    out_bits = tuple(index[p] for p in spec.outputs)
    out: FreeGroups = []
    for support, cells in zip(spec.tables.supports, spec.tables.rows, strict=True):
        reads, keys, outs = _cell_keys(support, in_bits, out_bits)
        # (input cell, successor) -> least output letter: the cells are written in
        # decreasing order, so each pair's least cell (least o_c: within one input cell the
        # output letter grows with the cell index) is written last; one sort then orders
        # every input cell's successors
        pairs = zip(map(add, keys, cells.tolist()[::-1]), outs, strict=True)
        edges: dict[int, tuple[list[int], list[int]]] = {}
        for key, o in sorted(dict(pairs).items()):
            t_list, o_list = edges.setdefault(key >> 32, ([], []))
            t_list.append(key & 0xFFFFFFFF)
            o_list.append(o)
        out.append((reads, edges))
    return out


def free_edges_lists(spec: Spec) -> tuple[list[int], list[int], list[int]]:
    """The free arena's ``(target, choice, indptr)`` from the local tables in plain Python
    (the same edges as :func:`free_arena`'s numpy build)."""
    n_in = spec.num_inputs
    target: list[int] = []
    choice: list[int] = []
    indptr = [0]
    for reads, edges in free_groups_lists(spec):
        for i in range(n_in):
            t_list, o_list = edges[i & reads]
            target += t_list
            choice += o_list
            indptr.append(len(target))
    return target, choice, indptr


def _free_edges_small(spec: Spec) -> tuple[Int64s, Int64s, Int64s]:
    """:func:`free_edges_lists` as arrays."""
    target, choice, indptr = free_edges_lists(spec)
    return (
        np.array(target, dtype=np.int64),
        np.array(choice, dtype=np.int64),
        np.array(indptr, dtype=np.int64),
    )


def _free(spec: Spec, indptr: Int64s, target: Int64s, choice: Int64s) -> Arena:
    n_q = spec.dfa.num_states
    goal = np.zeros(n_q, dtype=bool)
    goal[list(spec.dfa.accepting)] = True
    return Arena(
        n_in=spec.num_inputs,
        indptr=indptr,
        target=target,
        choice=choice,
        emitted=choice,
        goal=goal,
        cell=np.zeros(n_q, dtype=np.int64),
        dfa=np.arange(n_q, dtype=np.int64),
        initial=spec.dfa.initial,
        answers=spec.in_letter[:, None] | spec.out_letter[None, :],
        delta=spec.dfa.delta,
    )
