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
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.monitor import Monitor
from tlswarm.agents.planning.product import ProductPlanner
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import Cell, Grid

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
        if labels is not None:
            given = np.asarray(labels, dtype=object)
            if given.shape != k.shape:
                raise ExploreError(f"labels have shape {given.shape}; expected {k.shape}")
            for r, c in np.argwhere(f).tolist():
                lab[r, c] = frozenset(given[r, c])
        for arr in (k, f, lab):
            arr.setflags(write=False)
        object.__setattr__(self, "known", k)
        object.__setattr__(self, "free", f)
        object.__setattr__(self, "labels", lab)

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
        labels = self.labels.copy()
        rows, cols = self.shape
        for reading in readings:
            if isinstance(reading, tuple):
                cell, is_free, names = reading
            elif isinstance(reading, dict):
                cell, is_free, names = reading["cell"], reading["free"], reading["labels"]
            else:
                cell, is_free, names = reading.cell, reading.free, reading.labels
            r, c = (int(x) for x in cell)
            if not (0 <= r < rows and 0 <= c < cols):
                raise ExploreError(f"reading of cell {[r, c]} is off the {rows}x{cols} map")
            known[r, c] = True
            free[r, c] = bool(is_free)
            labels[r, c] = frozenset(names) if is_free else _EMPTY
        return Knowledge(known=known, free=free, labels=labels)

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
    ts = knowledge.transition_system()
    planner = ProductPlanner(ts, dfa)
    # One search serves both questions: the cheapest goal, and when there is none the whole
    # reachable known product, which is what frontier ranking needs.
    reach = planner.reach(here, q)
    if reach.goal is not None:
        s, qg = reach.goal
        path = [ts.key(i) for i in reach.path_to(s, qg)]
        return Decision(
            mode="plan",
            path=path,
            frontier=None,
            reason=f"satisfying path of {len(path) - 1} moves in the known map",
            cost=len(path) - 1,
        )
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
        return Decision(
            mode="unsatisfiable",
            path=[here],
            frontier=None,
            reason=(
                "unsatisfiable in this world: no satisfying path in the known map and no "
                "frontier reachable without a bad prefix"
            ),
        )
    aspects = np.array([_aspect(monitor, k) for k in range(dfa.num_states)])
    # lexsort: the last key is the primary one.
    order = np.lexsort((qa, frontier[fi, 1], frontier[fi, 0], dist[fi, qa], -aspects[qa], qa != q))
    best = int(order[0])
    target = (int(frontier[fi[best], 0]), int(frontier[fi[best], 1]))
    qt = int(qa[best])
    path = [ts.key(i) for i in reach.path_to(int(ids[fi[best]]), qt)]
    change = "unchanged" if qt == q else f"{q} -> {qt}"
    return Decision(
        mode="frontier",
        path=path,
        frontier=target,
        reason=(
            f"no satisfying path in the known map; frontier {list(target)} at {len(path) - 1} "
            f"moves, DFA state {change}, future aspect {aspects[qt]:g}"
        ),
        cost=len(path) - 1,
    )
