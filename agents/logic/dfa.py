"""The DFA value type over the alphabet 2^AP: immutable, validated, with minimisation."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from tlswarm.core.errors import TlswarmError


class AutomatonError(TlswarmError):
    """An automaton was built from inconsistent parts (a programming error or a bad model file)."""


@dataclass(frozen=True, eq=False)
class DFA:
    """A complete deterministic automaton over letters = sets of propositions.

    Letters are encoded as bitmasks: bit ``i`` of a letter is set when ``propositions[i]``
    holds. ``delta[q, letter]`` is the successor of state ``q``. For the DFA of good prefixes
    of an scLTL formula, ``accepting`` holds the good states (absorbing: once a prefix is good
    every extension is good) and ``rejecting`` the states from which no accepting state is
    reachable (bad prefixes). Both are derived where not given.

    Construct with keywords only; the arrays are copied and made read-only.
    """

    propositions: tuple[str, ...]
    delta: npt.NDArray[np.int32]
    initial: int
    accepting: frozenset[int]
    rejecting: frozenset[int]  # derived in __init__ where not given

    def __init__(
        self,
        *,
        propositions: Sequence[str],
        delta: npt.ArrayLike,
        initial: int,
        accepting: Iterable[int],
        rejecting: Iterable[int] | None = None,
    ) -> None:
        props = tuple(propositions)
        if len(set(props)) != len(props):
            raise AutomatonError(f"duplicate propositions in {props}")
        table = np.array(delta, dtype=np.int32, copy=True)
        if table.ndim != 2 or table.shape[0] == 0:
            raise AutomatonError(f"delta must be a non-empty 2-D table, got shape {table.shape}")
        n, width = table.shape
        if width != 1 << len(props):
            raise AutomatonError(
                f"delta has {width} columns but {len(props)} propositions need {1 << len(props)}"
            )
        if table.min() < 0 or table.max() >= n:
            raise AutomatonError(f"delta refers to a state outside 0..{n - 1}")
        if not 0 <= initial < n:
            raise AutomatonError(f"initial state {initial} is outside 0..{n - 1}")
        acc = frozenset(int(q) for q in accepting)
        if any(not 0 <= q < n for q in acc):
            raise AutomatonError(f"accepting states {sorted(acc)} are outside 0..{n - 1}")
        table.setflags(write=False)
        object.__setattr__(self, "propositions", props)
        object.__setattr__(self, "delta", table)
        object.__setattr__(self, "initial", int(initial))
        object.__setattr__(self, "accepting", acc)
        rej = dead_states(table, acc) if rejecting is None else frozenset(int(q) for q in rejecting)
        object.__setattr__(self, "rejecting", rej)

    @classmethod
    def trusted(
        cls,
        *,
        propositions: tuple[str, ...],
        delta: npt.NDArray[np.int32],
        accepting: frozenset[int],
        rejecting: frozenset[int],
    ) -> DFA:
        """A DFA with initial state 0 from parts its builder guarantees valid (the
        translator's own tables), without the copy and checks: for a 2-state automaton
        those cost about as much as the translation. ``delta`` is taken over (made read-only)."""
        if delta.dtype != np.int32 or delta.ndim != 2 or delta.shape[1] != 1 << len(propositions):
            raise AutomatonError(f"delta of shape {delta.shape} for {len(propositions)} props")
        delta.setflags(write=False)
        self = object.__new__(cls)
        # One dict update, not five frozen-field assignments (this is the whole point).
        self.__dict__.update(
            propositions=propositions,
            delta=delta,
            initial=0,
            accepting=accepting,
            rejecting=rejecting,
        )
        return self

    # -- basic queries ---------------------------------------------------------------------
    @property
    def num_states(self) -> int:
        return int(self.delta.shape[0])

    @property
    def num_letters(self) -> int:
        return int(self.delta.shape[1])

    def letter(self, true_props: Iterable[str]) -> int:
        """The bitmask of a set of true propositions; names not in the automaton are ignored."""
        index = {p: i for i, p in enumerate(self.propositions)}
        mask = 0
        for p in true_props:
            i = index.get(p)
            if i is not None:
                mask |= 1 << i
        return mask

    def letter_props(self, letter: int) -> frozenset[str]:
        return frozenset(p for i, p in enumerate(self.propositions) if letter >> i & 1)

    def step(self, state: int, letter: int) -> int:
        return int(self.delta[state, letter])

    def run(self, word: Iterable[Iterable[str]], start: int | None = None) -> list[int]:
        """States visited on a word of letters (sets of names): the start state first."""
        q = self.initial if start is None else start
        states = [q]
        for letter in word:
            q = self.step(q, self.letter(letter))
            states.append(q)
        return states

    def accepts(self, word: Iterable[Iterable[str]]) -> bool:
        return self.run(word)[-1] in self.accepting

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DFA):
            return NotImplemented
        return (
            self.propositions == other.propositions
            and self.initial == other.initial
            and self.accepting == other.accepting
            and self.rejecting == other.rejecting
            and np.array_equal(self.delta, other.delta)
        )

    def __hash__(self) -> int:
        return hash((self.propositions, self.initial, self.accepting, self.delta.tobytes()))

    def __repr__(self) -> str:
        return (
            f"DFA(states={self.num_states}, propositions={list(self.propositions)}, "
            f"initial={self.initial}, accepting={sorted(self.accepting)})"
        )

    # -- transformations ------------------------------------------------------------------
    def reachable(self) -> npt.NDArray[np.bool_]:
        """Boolean mask of the states reachable from the initial state."""
        return reachable_states(self.delta, self.initial)

    def minimize(self) -> DFA:
        """The minimal complete DFA of the same language, states renumbered in BFS order.

        Moore partition refinement, vectorised over all letters at once; the BFS numbering
        makes equal languages give equal (``==``) automata.
        """
        delta, accepting = minimal_table(self.delta, self.initial, self.accepting, self.reachable())
        return DFA(propositions=self.propositions, delta=delta, initial=0, accepting=accepting)


def minimal_table(
    delta: npt.NDArray[np.integer[Any]],
    initial: int,
    accepting: Iterable[int],
    reachable: npt.NDArray[np.bool_],
) -> tuple[npt.NDArray[np.int64], set[int]]:
    """The minimal automaton of a complete transition table, numbered in BFS order from 0.

    Shared by DFA (columns = letters of 2^AP) and traces.EventDFA (columns = events): trim to
    the ``reachable`` states, Moore refinement over every column at once, then number the
    blocks in BFS order from the initial one, visiting columns left to right.
    """
    keep = np.flatnonzero(reachable)
    remap = -np.ones(delta.shape[0], dtype=np.int64)
    remap[keep] = np.arange(keep.size)
    table = remap[delta[keep]]
    accepting = [q for q in accepting if remap[q] >= 0]
    block = np.zeros(keep.size, dtype=np.int64)
    block[[int(remap[q]) for q in accepting]] = 1
    n_blocks = np.unique(block).size
    while True:
        signature = np.concatenate([block[:, None], block[table]], axis=1)
        _, new_block = np.unique(signature, axis=0, return_inverse=True)
        block = new_block.ravel()
        count = int(block.max()) + 1
        if count == n_blocks:
            break
        n_blocks = count
    rep = np.zeros(n_blocks, dtype=np.int64)
    rep[block] = np.arange(keep.size)
    quotient = block[table[rep]]
    start = int(block[remap[initial]])
    order = [start]
    position = {start: 0}
    for b in order:
        for c in quotient[b]:
            c = int(c)
            if c not in position:
                position[c] = len(order)
                order.append(c)
    perm = np.array(order)
    inverse = np.empty(n_blocks, dtype=np.int64)
    inverse[perm] = np.arange(n_blocks)
    return inverse[quotient[perm]], {int(inverse[block[remap[q]]]) for q in accepting}


def reachable_states(delta: npt.NDArray[np.integer[Any]], initial: int) -> npt.NDArray[np.bool_]:
    """Boolean mask of the states reachable from ``initial`` (frontier-wise, all columns)."""
    seen = np.zeros(delta.shape[0], dtype=bool)
    seen[initial] = True
    frontier = np.array([initial])
    while frontier.size:
        succ = np.unique(delta[frontier].ravel())
        new = succ[~seen[succ]]
        seen[new] = True
        frontier = new
    return seen


def dead_states(delta: npt.NDArray[np.integer[Any]], accepting: frozenset[int]) -> frozenset[int]:
    """States from which no accepting state can be reached (backward search over delta)."""
    n = delta.shape[0]
    alive = np.zeros(n, dtype=bool)
    alive[list(accepting)] = True
    while True:
        grown = alive | alive[delta].any(axis=1)
        if np.array_equal(grown, alive):
            break
        alive = grown
    return frozenset(int(q) for q in np.flatnonzero(~alive))
