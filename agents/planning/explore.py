"""One robot on a partially known grid (DESIGN.md §5): what it knows and what it does next.

The robot calls ``decide`` every tick with its knowledge, its cell and the DFA state reached by
the word it has read so far (the labels of every cell it stood in, the current one included):

1. a satisfying continuation in the product of the *known* free cells with the DFA -> "plan";
2. else the frontier cells (known free cells with an unknown 4-neighbour), reached through known
   free cells only, never through a bad DFA state, ranked by: arrival DFA state unchanged first,
   then larger future aspect, then fewer moves, then (row, col), then DFA state -> "frontier";
3. else "unsatisfiable" (in this world), and "satisfied" once the DFA state is accepting.

Soundness holds for every task; completeness holds for tasks whose set of good prefixes is
closed under inserting letters (see docs/planning.md for the proof sketch and a counterexample
outside that class).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.monitor import Monitor
from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import Cell, Grid

if TYPE_CHECKING:  # imported where used: the bitset search of small maps needs neither
    from tlswarm.agents.planning.transition_system import TransitionSystem

Mode = Literal["plan", "frontier", "satisfied", "unsatisfiable"]
_EMPTY: frozenset[str] = frozenset()


class ExploreError(TlswarmError):
    """Knowledge or a decision query is inconsistent (a reading off the map, a robot on a wall)."""


@dataclass(frozen=True, eq=False)
class Knowledge:
    """What one robot knows of the grid: which cells were sensed, and what they hold.

    ``known[r, c]`` says the cell was sensed; ``free`` and ``labels`` are meaningful only where
    ``known`` (unknown cells read as not free, unlabelled). Cells outside the shape are walls.
    Arrays are copied and read-only; ``update`` returns a new value.
    """

    known: npt.NDArray[np.bool_]
    free: npt.NDArray[np.bool_]
    labels: npt.NDArray[np.object_]  # of frozenset[str]

    def __init__(
        self, *, known: npt.ArrayLike, free: npt.ArrayLike, labels: npt.ArrayLike | None = None
    ) -> None:
        k = np.array(known, dtype=bool, copy=True)
        f = np.array(free, dtype=bool, copy=True)
        if k.ndim != 2 or f.shape != k.shape:
            raise ExploreError(f"known {k.shape} and free {f.shape} must be 2-D of one shape")
        f &= k
        lab = np.empty(k.shape, dtype=object)
        lab.fill(_EMPTY)
        labelled: dict[int, frozenset[str]] = {}
        if labels is not None:
            given = np.asarray(labels, dtype=object)
            if given.shape != k.shape:
                raise ExploreError(f"labels have shape {given.shape}; expected {k.shape}")
            cols = k.shape[1]
            for r, c in np.argwhere(f).tolist():
                names = lab[r, c] = frozenset(given[r, c])
                if names:
                    labelled[r * cols + c] = names
        for arr in (k, f, lab):
            arr.setflags(write=False)
        object.__setattr__(self, "known", k)
        object.__setattr__(self, "free", f)
        object.__setattr__(self, "labels", lab)
        object.__setattr__(self, "_labelled", labelled)

    @property
    def labelled(self) -> dict[int, frozenset[str]]:
        """The free cells with a non-empty label set, by flat index r * cols + c (a copy):
        the few cells where a robot's DFA may step, kept up to date by ``update``."""
        return dict(self.__dict__["_labelled"])

    @staticmethod
    def blank(shape: tuple[int, int]) -> Knowledge:
        """Nothing known yet on a grid of this shape."""
        return Knowledge(known=np.zeros(shape, dtype=bool), free=np.zeros(shape, dtype=bool))

    @staticmethod
    def from_grid(grid: Grid, known: npt.NDArray[np.bool_] | None = None) -> Knowledge:
        """The grid's truth on the ``known`` cells (all cells when None)."""
        mask = np.ones(grid.shape, dtype=bool) if known is None else np.asarray(known, dtype=bool)
        return Knowledge(known=mask, free=grid.free, labels=grid.labels)

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.known.shape[0]), int(self.known.shape[1]))

    def update(self, readings: Iterable[Any]) -> Knowledge:
        """A new value with these readings applied (the latest reading of a cell wins).

        A reading has ``cell`` ([row, col]), ``free`` and ``labels`` (names), as attributes
        (``wire`` messages), dict keys, or a ``(cell, free, labels)`` tuple.
        """
        known = self.known.copy()
        free = self.free.copy()
        # The label array (objects) is copied only when a reading changes a cell's labels:
        # most readings leave them empty where they were empty, and copying it was a quarter
        # of an update. Values are read-only, so sharing an unchanged one is safe.
        labels = self.labels
        copied = False
        labelled: dict[int, frozenset[str]] = dict(self.__dict__["_labelled"])
        rows, cols = self.shape
        for reading in readings:
            if isinstance(reading, tuple):
                cell, is_free, names = reading
            elif isinstance(reading, dict):
                cell, is_free, names = reading["cell"], reading["free"], reading["labels"]
            else:
                cell, is_free, names = reading.cell, reading.free, reading.labels
            if len(cell) != 2:
                raise ExploreError(f"reading of cell {list(cell)} is not a (row, col) pair")
            r, c = int(cell[0]), int(cell[1])
            if not (0 <= r < rows and 0 <= c < cols):
                raise ExploreError(f"reading of cell {[r, c]} is off the {rows}x{cols} map")
            known[r, c] = True
            free[r, c] = bool(is_free)
            cell_labels = frozenset(names) if is_free else _EMPTY
            if labels[r, c] != cell_labels:
                if not copied:
                    labels, copied = labels.copy(), True
                labels[r, c] = cell_labels
            if cell_labels:
                labelled[r * cols + c] = cell_labels
            else:
                labelled.pop(r * cols + c, None)
        # The arrays are fresh copies of a valid value with each reading applied as the
        # constructor would normalise it (free only where known, labels only where free), so
        # they are taken as they are: re-checking them cell by cell was most of an update.
        return Knowledge._trusted(known, free, labels, labelled)

    @staticmethod
    def _trusted(
        known: npt.NDArray[np.bool_],
        free: npt.NDArray[np.bool_],
        labels: npt.NDArray[np.object_],
        labelled: dict[int, frozenset[str]],
    ) -> Knowledge:
        value = object.__new__(Knowledge)
        for name, arr in (("known", known), ("free", free), ("labels", labels)):
            arr.setflags(write=False)
            object.__setattr__(value, name, arr)
        object.__setattr__(value, "_labelled", labelled)
        return value

    def frontier_mask(self) -> npt.NDArray[np.bool_]:
        """Known free cells with at least one unknown 4-neighbour inside the map."""
        unknown = np.zeros((self.shape[0] + 2, self.shape[1] + 2), dtype=bool)
        unknown[1:-1, 1:-1] = ~self.known
        near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
        return self.free & near

    def frontier_cells(self) -> list[Cell]:
        return [(int(r), int(c)) for r, c in np.argwhere(self.frontier_mask())]

    def transition_system(self) -> TransitionSystem:
        """The known free cells as a 4-connected transition system."""
        from tlswarm.agents.planning.transition_system import TransitionSystem

        return TransitionSystem.from_mask(self.free, self.labels)


@dataclass(frozen=True, kw_only=True)
class Decision:
    """What the robot does next.

    ``path`` starts at the robot's cell: the satisfying path ("plan"), the path to the chosen
    frontier cell ("frontier"), or just the robot's cell ("satisfied", "unsatisfiable").
    ``cost`` is the path's number of moves.
    """

    mode: Mode
    path: list[Cell]
    frontier: Cell | None
    reason: str
    cost: int = 0


def _aspect(monitor: Monitor, q: int) -> float:
    """The monitor's future aspect of ``q`` (+inf where no bad prefix is reachable)."""
    return float(monitor.future_aspect(q))


def decide(
    knowledge: Knowledge, dfa: DFA, monitor: Monitor, cell: Cell, dfa_state: int
) -> Decision:
    """The single-robot step of DESIGN.md §5; pure, deterministic.

    ``monitor`` is the LTL3 monitor of ``dfa``; ``dfa_state`` is the state after reading the
    labels of every cell visited so far, ``cell``'s included.
    """
    here = (int(cell[0]), int(cell[1]))
    q = int(dfa_state)
    if not 0 <= q < dfa.num_states:
        raise ExploreError(f"DFA state {dfa_state} is outside 0..{dfa.num_states - 1}")
    if q in dfa.accepting:
        return Decision(
            mode="satisfied", path=[here], frontier=None, reason="the word read is a good prefix"
        )
    if q in dfa.rejecting:
        return Decision(
            mode="unsatisfiable",
            path=[here],
            frontier=None,
            reason="unsatisfiable in this world: the word read is already a bad prefix",
        )
    rows, cols = knowledge.shape
    if not (0 <= here[0] < rows and 0 <= here[1] < cols and knowledge.free[here]):
        raise ExploreError(f"robot cell {list(here)} is not a known free cell of the map")
    if rows * cols <= BITSET_CELLS:
        return _decide_bits(knowledge, dfa, monitor, here, q)
    return _decide_product(knowledge, dfa, monitor, here, q)


#: Maps of up to this many cells are searched on bitsets (``_decide_bits``), larger ones on the
#: product's CSR arrays (``_decide_product``): a bitset step costs O(cells / 64) machine words,
#: so a long winding corridor on a huge map would cost O(cells^2 / 64) in all.
BITSET_CELLS = 1 << 14


def _unsatisfiable(here: Cell) -> Decision:
    return Decision(
        mode="unsatisfiable",
        path=[here],
        frontier=None,
        reason=(
            "unsatisfiable in this world: no satisfying path in the known map and no "
            "frontier reachable without a bad prefix"
        ),
    )


def _plan_found(path: list[Cell]) -> Decision:
    return Decision(
        mode="plan",
        path=path,
        frontier=None,
        reason=f"satisfying path of {len(path) - 1} moves in the known map",
        cost=len(path) - 1,
    )


def _frontier_found(path: list[Cell], target: Cell, q: int, qt: int, aspect: float) -> Decision:
    change = "unchanged" if qt == q else f"{q} -> {qt}"
    return Decision(
        mode="frontier",
        path=path,
        frontier=target,
        reason=(
            f"no satisfying path in the known map; frontier {list(target)} at {len(path) - 1} "
            f"moves, DFA state {change}, future aspect {aspect:g}"
        ),
        cost=len(path) - 1,
    )


def _decide_product(
    knowledge: Knowledge, dfa: DFA, monitor: Monitor, here: Cell, q: int
) -> Decision:
    """``decide`` on the product's CSR arrays (``ProductPlanner``): one FIFO search."""
    from tlswarm.agents.planning.product import ProductPlanner

    cols = knowledge.shape[1]
    ts = knowledge.transition_system()
    planner = ProductPlanner(ts, dfa)
    # One search serves both questions: the cheapest goal, and when there is none the whole
    # reachable known product, which is what frontier ranking needs.
    reach = planner.reach(here, q)
    if reach.goal is not None:
        s, qg = reach.goal
        return _plan_found([ts.key(i) for i in reach.path_to(s, qg)])
    frontier = np.argwhere(knowledge.frontier_mask())
    if frontier.size:
        # States are numbered in row-major order of their cells, so a binary search maps cells
        # to state indices without a Python loop.
        assert ts.cells is not None
        flat = ts.cells[:, 0] * cols + ts.cells[:, 1]
        ids = np.searchsorted(flat, frontier[:, 0] * cols + frontier[:, 1]).astype(np.int64)
        dist = reach.dist[ids]  # (frontier cells, DFA states); -1 = not reachable
        fi, qa = np.nonzero(dist >= 0)
    else:
        fi = qa = np.zeros(0, dtype=np.int64)
    if fi.size == 0:
        return _unsatisfiable(here)
    aspects = np.array([_aspect(monitor, k) for k in range(dfa.num_states)])
    # lexsort: the last key is the primary one.
    order = np.lexsort((qa, frontier[fi, 1], frontier[fi, 0], dist[fi, qa], -aspects[qa], qa != q))
    best = int(order[0])
    target = (int(frontier[fi[best], 0]), int(frontier[fi[best], 1]))
    qt = int(qa[best])
    path = [ts.key(i) for i in reach.path_to(int(ids[fi[best]]), qt)]
    return _frontier_found(path, target, q, qt, float(aspects[qt]))


# --- the same search on bitsets -----------------------------------------------------------------
# A cell (r, c) is bit r * (cols + 1) + c of a Python int; the spare column is never free, so a
# shift by one never wraps a row into the next. One breadth-first level of the product is then a
# few shifts, ands and ors per DFA state instead of a Python step per product state.
#
# Which path the FIFO search of ``_decide_product`` returns: it dequeues level by level, and
# within a level in the order of discovery; by induction on the level, that order is the
# lexicographic order of the move sequences (moves in CSR order: N, S, W, E) of the
# lexicographically least shortest path to each product state, and a state's parent pointers
# follow that path. So "the first goal dequeued" is the goal of the least move sequence among
# the nearest goals, and the path to a state is the least of its shortest paths: both are found
# by a walk from the start that takes, at each step, the first move that stays on a shortest
# path to the target set (the states that can still reach it in the remaining moves).


def _bits(mask: npt.NDArray[np.bool_], cols: int) -> int:
    """A boolean (rows, cols) array as an int, cell (r, c) at bit r * (cols + 1) + c."""
    padded = np.zeros((mask.shape[0], cols + 1), dtype=bool)
    padded[:, :cols] = mask
    return int.from_bytes(np.packbits(padded, bitorder="little").tobytes(), "little")


def _spread(bits: int, width: int) -> int:
    """The 4-neighbours of a set of cells (unmasked: callers and it with a set of real cells)."""
    return (bits >> width) | (bits << width) | (bits >> 1) | (bits << 1)


class _Layers(NamedTuple):  # not a dataclass: a tenth of the class creation at import
    """A breadth-first search of the product on bitsets, from one (cell, DFA state)."""

    width: int
    free: int
    # moves[q]: (q2, cells) pairs: entering one of ``cells`` from DFA state q leads to q2 (a
    # non-rejecting state); empty for good and bad states (never expanded), made for the
    # states the search met.
    moves: dict[int, list[tuple[int, int]]]
    letter_at: dict[int, int]  # bit -> letter, for cells whose letter is not 0
    step: list[list[int]]
    levels: list[dict[int, int]]  # levels[d][q]: the cells first reached at depth d with q
    seen: dict[int, int]  # seen[q]: the cells reached with q at any depth
    frontier: int  # known free cells with an unknown 4-neighbour
    # The good product states of the last level (the nearest goals), or None: no goal reached.
    goals: dict[int, int] | None = None

    @staticmethod
    def search(knowledge: Knowledge, dfa: DFA, start: int, q0: int) -> _Layers:
        cols = knowledge.shape[1]
        width = cols + 1
        free = _bits(knowledge.free, cols)
        frontier = free & _spread(_bits(~knowledge.known, cols), width)
        step: list[list[int]] = dfa.delta.tolist()
        # The few labelled cells, grouped by letter; every other free cell reads letter 0.
        letter_of: dict[frozenset[str], int] = {}
        letter_at: dict[int, int] = {}
        by_letter: dict[int, int] = {}
        for at, names in knowledge.__dict__["_labelled"].items():
            letter = letter_of.get(names)
            if letter is None:
                letter = letter_of[names] = dfa.letter(names)
            if letter:
                r, c = divmod(at, cols)
                bit = r * width + c
                letter_at[bit] = letter
                by_letter[letter] = by_letter.get(letter, 0) | (1 << bit)
        plain = free
        for cells in by_letter.values():
            plain &= ~cells
        groups = [(0, plain), *sorted(by_letter.items())]
        accepting, rejecting = dfa.accepting, dfa.rejecting
        moves: dict[int, list[tuple[int, int]]] = {}

        def moves_of(q: int) -> list[tuple[int, int]]:
            """Made for the DFA states the search meets (a task's DFA can have thousands)."""
            out = moves.get(q)
            if out is None:
                into: dict[int, int] = {}
                if q not in accepting and q not in rejecting:
                    for letter, cells in groups:
                        q2 = step[q][letter]
                        if q2 not in rejecting and cells:
                            into[q2] = into.get(q2, 0) | cells
                out = moves[q] = sorted(into.items())
            return out

        # avail[q]: the cells not reached yet with DFA state q (all free cells at first).
        # Where no good DFA state can be reached at all (not with every letter the map holds),
        # the decision is a frontier, and one the DFA state keeps comes first: the search may
        # stop at the first depth where it meets a frontier cell without leaving q0.
        stop = frontier if frontier and not _may_accept(dfa, q0, {0, *by_letter}) else 0
        avail: dict[int, int] = {q0: free & ~(1 << start)}
        level = {q0: 1 << start}
        levels = [level]
        goals: dict[int, int] | None = None
        while not (stop and level.get(q0, 0) & stop):
            found: dict[int, int] = {}
            for q, cells in level.items():
                out = moves.get(q)
                if out is None:
                    out = moves_of(q)
                if not out:
                    continue
                near = (cells >> width) | (cells << width) | (cells >> 1) | (cells << 1)
                for q2, into_cells in out:
                    left = avail.get(q2, free)
                    hit = near & into_cells & left
                    if hit:
                        avail[q2] = left ^ hit
                        found[q2] = found.get(q2, 0) | hit
            if not found:
                break
            level = found
            levels.append(level)
            if not accepting.isdisjoint(level):
                # The nearest goals are all a decision needs: the search stops at them.
                goals = {q2: cells for q2, cells in level.items() if q2 in accepting}
                break
        return _Layers(
            width=width,
            free=free,
            moves=moves,
            letter_at=letter_at,
            step=step,
            levels=levels,
            seen=_seen(free, avail),
            frontier=frontier,
            goals=goals,
        )

    def least_path(self, depth: int, targets: dict[int, int], start: int, q0: int) -> list[int]:
        """The bits of the lexicographically least shortest path to ``targets`` (DFA state ->
        cells, all at ``depth``), the start's included."""
        width, moves = self.width, self.moves
        on = [dict[int, int]() for _ in range(depth + 1)]
        on[depth] = targets
        for d in range(depth - 1, -1, -1):
            after = on[d + 1]
            here: dict[int, int] = {}
            for q, cells in self.levels[d].items():
                ahead = 0
                for q2, into_cells in moves.get(q, ()):
                    ahead |= after.get(q2, 0) & into_cells
                if ahead:
                    back = cells & _spread(ahead, width)
                    if back:
                        here[q] = back
            on[d] = here
        path = [start]
        s, q = start, q0
        free, letter_at, step = self.free, self.letter_at, self.step
        for d in range(1, depth + 1):
            after = on[d]
            for delta in (-width, width, -1, 1):  # N, S, W, E: MOVES order
                t = s + delta
                if t < 0 or not free >> t & 1:
                    continue
                q2 = step[q][letter_at.get(t, 0)]
                if after.get(q2, 0) >> t & 1:
                    s, q = t, q2
                    break
            else:  # pragma: no cover - a state on a shortest path has a successor on it
                raise AssertionError("no move stays on a shortest path")
            path.append(s)
        return path


def _may_accept(dfa: DFA, q: int, letters: set[int]) -> bool:
    """Whether some good DFA state follows ``q`` on a word of these letters (an upper bound of
    what the product can reach: any path's letters are among the map's)."""
    step, accepting = dfa.delta, dfa.accepting
    seen, todo = {q}, [q]
    while todo:
        p = todo.pop()
        if p in accepting:
            return True
        for letter in letters:
            p2 = int(step[p, letter])
            if p2 not in seen:
                seen.add(p2)
                todo.append(p2)
    return False


def _seen(free: int, avail: dict[int, int]) -> dict[int, int]:
    return {q: free & ~left for q, left in avail.items() if free & ~left}


def _cell(bit: int, width: int) -> Cell:
    r, c = divmod(bit, width)
    return (r, c)


def _decide_bits(knowledge: Knowledge, dfa: DFA, monitor: Monitor, here: Cell, q: int) -> Decision:
    """``decide`` on bitsets: the decisions of ``_decide_product``, in a fraction of its time."""
    cols = knowledge.shape[1]
    width = cols + 1
    start = here[0] * width + here[1]
    layers = _Layers.search(knowledge, dfa, start, q)
    if layers.goals is not None:
        path = layers.least_path(len(layers.levels) - 1, layers.goals, start, q)
        return _plan_found([_cell(b, width) for b in path])
    frontier = layers.frontier
    if not frontier:
        return _unsatisfiable(here)
    # _decide_product's ranking: DFA state unchanged first, then larger future aspect (both
    # per DFA state), then fewer moves, then (row, col), which is bit order, then DFA state.
    reached = [q2 for q2, cells in layers.seen.items() if cells & frontier]
    if not reached:
        return _unsatisfiable(here)
    aspects = {q2: _aspect(monitor, q2) for q2 in reached}
    first = min((q2 != q, -aspects[q2]) for q2 in reached)
    group = [q2 for q2 in reached if (q2 != q, -aspects[q2]) == first]
    for depth, level in enumerate(layers.levels):
        best: tuple[int, int] | None = None
        for q2 in group:
            hit = level.get(q2, 0) & frontier
            if hit:
                found = ((hit & -hit).bit_length() - 1, q2)
                if best is None or found < best:
                    best = found
        if best is not None:
            bit, qt = best
            target = _cell(bit, width)
            path = layers.least_path(depth, {qt: 1 << bit}, start, q)
            return _frontier_found([_cell(b, width) for b in path], target, q, qt, aspects[qt])
    raise AssertionError("a reached frontier cell is at some depth")  # pragma: no cover
