"""Grid navigation for team robots: breadth-first fields and paths, moves, the rally walk."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from tlswarm.agents.minds.common import action_along
from tlswarm.agents.planning.explore import Knowledge
from tlswarm.core.grid import MOVES, Cell
from tlswarm.wire.messages import Action, Mode

_OFFSETS = tuple(MOVES.values())  # N, S, W, E: the tie-breaking order everywhere


@dataclass(frozen=True, kw_only=True)
class Move:
    """A team robot's choice for one tick: the action (and events to serve), and what its
    Status says of it (mode, plan from its cell, frontier, reason)."""

    action: Action
    serve: tuple[str, ...] = ()
    mode: Mode
    plan: Sequence[Cell]
    frontier: Cell | None = None
    reason: str

    @staticmethod
    def along(path: Sequence[Cell], mode: Mode, reason: str, frontier: Cell | None = None) -> Move:
        """The first step of ``path`` (a stay when it has none)."""
        return Move(
            action=action_along(path), mode=mode, plan=path, frontier=frontier, reason=reason
        )


def stay(cell: Cell, mode: Mode, reason: str) -> Move:
    """Standing still at ``cell``."""
    return Move(action="stay", mode=mode, plan=(cell,), reason=reason)


@dataclass(frozen=True, eq=False)
class Field:
    """Breadth-first distances (moves) from one source cell; -1 where unreachable."""

    source: Cell
    dist: np.ndarray

    def reach(self, cell: Cell) -> int | None:
        d = int(self.dist[cell[0], cell[1]])
        return None if d < 0 else d

    def path_to(self, cell: Cell) -> list[Cell]:
        """A shortest path from the source to ``cell`` (both included); [] when unreachable.

        Walked back from ``cell``: each step goes to the first neighbour in MOVES order whose
        distance is one less, so the path is a deterministic function of the distances.
        """
        rows, cols = self.dist.shape
        d = self.reach(cell)
        if d is None:
            return []
        out = [cell]
        r, c = cell
        while d > 0:
            for dr, dc in _OFFSETS:
                nr, nc = r + dr, c + dc
                if 0 <= nr < rows and 0 <= nc < cols and self.dist[nr, nc] == d - 1:
                    r, c, d = nr, nc, d - 1
                    break
            out.append((r, c))
        out.reverse()
        return out


@lru_cache(maxsize=8)
def _grid_edges(rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """Both directions of every 4-neighbour pair of a rows x cols grid, as flat indices,
    sorted by source cell (so any subset of them is already in CSR order)."""
    idx = np.arange(rows * cols).reshape(rows, cols)
    a = np.concatenate([idx[:-1, :].ravel(), idx[:, :-1].ravel()])
    b = np.concatenate([idx[1:, :].ravel(), idx[:, 1:].ravel()])
    u, v = np.concatenate([a, b]), np.concatenate([b, a])
    order = np.argsort(u, kind="stable")
    return u[order], v[order].astype(np.int32)


def flood(passable: np.ndarray, source: Cell) -> Field:
    """Distances from ``source`` (passable or not) through passable cells: one breadth-first
    search in C (scipy's csgraph) on the grid graph restricted to passable cells."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import shortest_path

    ok = np.array(passable, dtype=bool, copy=True)
    rows, cols = ok.shape
    ok[source] = True
    n = rows * cols
    u, v = _grid_edges(rows, cols)
    flat = ok.ravel()
    keep = flat[u] & flat[v]
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(np.bincount(u[keep], minlength=n), out=indptr[1:])
    graph = csr_matrix((np.ones(int(indptr[-1])), v[keep], indptr), shape=(n, n))
    s = source[0] * cols + source[1]
    far = shortest_path(graph, method="D", directed=True, unweighted=True, indices=s)
    dist = np.where(np.isfinite(far), far, -1).astype(np.int32).reshape(rows, cols)
    dist.setflags(write=False)
    return Field(source=source, dist=dist)


def optimistic(knowledge: Knowledge) -> np.ndarray:
    """Cells a robot may plan through towards a goal: known free cells and unknown cells.

    Unknown cells are assumed free; the robot senses them before it enters them (sensing range
    is at least one cell) and replans, so a wrong guess costs moves, never a collision.
    """
    return knowledge.free | ~knowledge.known


def rally(
    cell: Cell,
    target: Cell,
    zone: float,
    met: bool,
    route: Callable[[Cell], Sequence[Cell]],
    why: str,
) -> Move:
    """Wait where the team meets: stay once every robot waited for is in range (``met``) or,
    with nobody to wait for, inside the rally zone around ``target``; else walk to ``target``
    along ``route(target)`` (a shortest path from ``cell``, [] when unreachable)."""
    if met:
        return stay(cell, "idle", f"{why}: in range, waiting")
    if math.dist(cell, target) <= zone:
        return stay(cell, "idle", f"{why}: at the rally cell {list(target)}")
    path = route(target)
    if not path:
        return stay(cell, "idle", f"{why}: the rally cell is unreachable")
    return Move.along(path, "plan", f"{why}: to the rally cell")
