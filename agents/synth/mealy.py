"""The robot's Mealy transducer (Def. 2.14): extraction from a solved game and minimisation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tlswarm.agents.synth.game import Solution

Int64s = npt.NDArray[np.int64]


def refine(signature: Int64s, succ: Int64s) -> Int64s:
    """Coarsest partition of states that agrees with ``signature`` and is stable under ``succ``.

    ``signature`` is an ``(n, w)`` array of what each state shows (its outputs per letter),
    ``succ`` an ``(n, k)`` array of successor states (-1 = no transition on that letter).
    Moore-style refinement: blocks split until the blocks of the successors agree too. Block
    numbers are returned in order of first appearance by state index.
    """
    if signature.size + succ.size <= SMALL_TABLE:
        return _refine_small(signature, succ)
    block, count = _row_ids(signature)
    while True:
        nxt = np.where(succ >= 0, block[np.maximum(succ, 0)], -1)
        block, new_count = _row_ids(np.column_stack([block, nxt]))
        if new_count == count:
            return block
        count = new_count


def _row_ids(rows: Int64s) -> tuple[Int64s, int]:
    """An id per row, equal ids for equal rows, and the number of distinct rows: one lexsort
    over the columns (``np.unique(axis=0)`` sorts rows as byte strings, far slower)."""
    n = rows.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64), 0
    order = np.lexsort(rows.T[::-1])
    ordered = rows[order]
    fresh = np.ones(n, dtype=bool)
    fresh[1:] = (ordered[1:] != ordered[:-1]).any(axis=1)
    ids = np.empty(n, dtype=np.int64)
    ids[order] = np.cumsum(fresh) - 1
    return ids, int(ids.max()) + 1


# Machines with at most this many table cells are refined in plain Python: for them numpy's
# per-call cost (np.unique on rows) is most of the time.
SMALL_TABLE = 512


def _refine_small(signature: Int64s, succ: Int64s) -> Int64s:
    """:func:`refine` with dicts of tuples (the same partition; blocks numbered by first
    appearance)."""
    sig, nxt = signature.tolist(), succ.tolist()
    ids: dict[tuple[int, ...], int] = {}
    block = [ids.setdefault(tuple(row), len(ids)) for row in sig]
    count = len(ids)
    while True:
        ids = {}
        block = [
            ids.setdefault((block[q], *[block[t] if t >= 0 else -1 for t in row]), len(ids))
            for q, row in enumerate(nxt)
        ]
        if len(ids) == count:
            return np.array(block, dtype=np.int64)
        count = len(ids)


def bfs_order(initial: int, succ: Int64s) -> Int64s:
    """States reachable from ``initial`` in breadth-first order (successors in column order)."""
    rows = _distinct(succ)
    seen = {initial}
    order = [initial]
    for s in order:  # grows while walked
        for t in rows[s]:
            if t >= 0 and t not in seen:
                seen.add(t)
                order.append(t)
    return np.array(order, dtype=np.int64)


def _distinct(succ: Int64s) -> list[list[int]]:
    """Each row's distinct entries in order of first appearance (column order)."""
    n, w = succ.shape
    if succ.size <= SMALL_TABLE * 8:  # dict keys keep first appearance
        return [list(dict.fromkeys(row)) for row in succ.tolist()]
    # a (row, value) pair's first cell is its least flat index; those cells in flat order
    # are the rows' distinct entries in column order
    span = int(succ.max()) + 2
    pairs = np.arange(n, dtype=np.int64)[:, None] * span + (succ + 1)
    _, first = np.unique(pairs.reshape(-1), return_index=True)
    first.sort()
    values = succ.reshape(-1)[first]
    bounds = np.searchsorted(first, np.arange(n + 1, dtype=np.int64) * w).tolist()
    flat = values.tolist()
    return [flat[bounds[r] : bounds[r + 1]] for r in range(n)]


def quotient(block: Int64s, initial: int, *tables: Int64s) -> tuple[Int64s, list[Int64s]]:
    """The quotient machine numbered breadth-first from the initial block.

    ``tables[0]`` is the successor table (states); the other tables are copied per block from a
    representative. Returns the new successor table and the other tables.
    """
    succ = tables[0]
    n_blocks = int(block.max()) + 1
    _, rep = np.unique(block, return_index=True)  # the first state of each block
    rep = rep.astype(np.int64)
    bsucc = np.where(succ[rep] >= 0, block[np.maximum(succ[rep], 0)], -1)
    order = bfs_order(int(block[initial]), bsucc)
    renumber = np.full(n_blocks, -1, dtype=np.int64)
    renumber[order] = np.arange(order.size, dtype=np.int64)
    new_succ = np.where(bsucc[order] >= 0, renumber[np.maximum(bsucc[order], 0)], -1)
    return new_succ, [t[rep[order]] for t in tables[1:]]


@dataclass(frozen=True, eq=False)
class Mealy:
    """A Mealy transducer over input letters 0..2^|I|-1 (Def. 2.14), initial state 0.

    In state ``m`` on input letter ``i`` it emits the output letter ``output[m, i]`` (a bitmask
    over ``outputs``) and goes to ``next[m, i]``. On a map ``move[m, i]`` is the move code of
    ``game.MOVE_NAMES`` the robot makes (its output letter is the entered cell's labels);
    without one ``move`` is None. ``steps`` bounds the letters any run needs to satisfy the task.
    """

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    next: Int64s
    output: Int64s
    move: Int64s | None
    steps: int

    def __init__(
        self,
        *,
        inputs: tuple[str, ...],
        outputs: tuple[str, ...],
        next: Int64s,
        output: Int64s,
        move: Int64s | None,
        steps: int,
    ) -> None:
        nxt = np.array(next, dtype=np.int64)
        n, k = nxt.shape
        if k != 1 << len(inputs) or n == 0 or nxt.min() < 0 or nxt.max() >= n:
            raise ValueError("Mealy next table has the wrong shape or range")
        arrays = {"next": nxt, "output": np.array(output, dtype=np.int64)}
        if move is not None:
            arrays["move"] = np.array(move, dtype=np.int64)
        for name, arr in arrays.items():
            if arr.shape != (n, k):
                raise ValueError(f"Mealy {name} table has shape {arr.shape}, expected {(n, k)}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if move is None:
            object.__setattr__(self, "move", None)
        object.__setattr__(self, "inputs", tuple(inputs))
        object.__setattr__(self, "outputs", tuple(outputs))
        object.__setattr__(self, "steps", int(steps))

    @classmethod
    def trusted(
        cls,
        *,
        inputs: tuple[str, ...],
        outputs: tuple[str, ...],
        next: Int64s,
        output: Int64s,
        move: Int64s | None,
        steps: int,
    ) -> Mealy:
        """A transducer from read-only int64 tables built consistent here (the constructor's
        checks and copies skipped: on a tiny machine they cost more than building it)."""
        self = object.__new__(cls)
        for name, value in (
            ("inputs", tuple(inputs)),
            ("outputs", tuple(outputs)),
            ("next", next),
            ("output", output),
            ("move", move),
            ("steps", int(steps)),
        ):
            object.__setattr__(self, name, value)
        return self

    @property
    def num_states(self) -> int:
        return int(self.next.shape[0])

    def step(self, state: int, letter: int) -> tuple[int, int, int | None]:
        """``(next state, output letter, move code or None)`` on an input letter."""
        mv = None if self.move is None else int(self.move[state, letter])
        return int(self.next[state, letter]), int(self.output[state, letter]), mv

    def run(self, letters: list[int]) -> list[tuple[int, int | None]]:
        """The answers ``(output letter, move)`` to a sequence of input letters from state 0."""
        m, out = 0, []
        for i in letters:
            m, o, mv = self.step(m, i)
            out.append((o, mv))
        return out

    def minimize(self) -> Mealy:
        """The minimal equivalent transducer (same answers to every input sequence)."""
        sig = self.output if self.move is None else np.hstack([self.output, self.move])
        block = refine(sig, self.next)
        tables = [self.next, self.output] + ([] if self.move is None else [self.move])
        new_next, rest = quotient(block, 0, *tables)
        return Mealy(
            inputs=self.inputs,
            outputs=self.outputs,
            next=new_next,
            output=rest[0],
            move=None if self.move is None else rest[1],
            steps=self.steps,
        )


def extract(solution: Solution, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> Mealy:
    """The robot's positional strategy on the game nodes it can reach from the initial node,
    as a Mealy transducer (not yet minimised): states are those game nodes, numbered in
    breadth-first order. Needs a realizable solution."""
    if not solution.realizable:
        raise ValueError("extract needs a realizable game")
    a = solution.arena
    n_in = a.n_in
    letters = np.arange(n_in, dtype=np.int64)
    # Breadth-first by layers, each layer's answers computed at once.
    seen = np.zeros(a.n_env, dtype=bool)
    seen[a.initial] = True
    layer = np.array([a.initial], dtype=np.int64)
    nodes: list[Int64s] = []
    answers: list[tuple[Int64s, Int64s, Int64s]] = []
    while layer.size:
        target, emitted, choice = solution.answers(
            (layer[:, None] * n_in + letters[None, :]).reshape(-1)
        )
        nodes.append(layer)
        answers.append((target, emitted, choice))
        targets = np.unique(target)
        layer = targets[~seen[targets]]
        seen[layer] = True
    order = np.concatenate(nodes)
    target, emitted, choice = (
        np.concatenate([x[j] for x in answers]).reshape(order.size, n_in) for j in range(3)
    )
    remap = np.full(a.n_env, -1, dtype=np.int64)
    remap[order] = np.arange(order.size, dtype=np.int64)
    return Mealy(
        inputs=inputs,
        outputs=outputs,
        next=remap[target],
        output=emitted,
        move=None if a.ts is None else choice,
        steps=int(solution.rank_env[a.initial]),
    )
