"""Labelled transition systems (Def. 2.1) as CSR arrays, built from grid maps or networkx graphs."""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import MOVES, Grid


class TransitionSystemError(TlswarmError):
    """A transition system was built from inconsistent parts, or a state key is unknown."""


@dataclass(frozen=True, eq=False)
class TransitionSystem:
    """A finite directed graph of states with a set of true propositions per state.

    Edges are in CSR form: the successors of state ``i`` are
    ``indices[indptr[i]:indptr[i + 1]]`` in that order (the order fixes tie-breaking of the
    planners), with ``weights`` aligned to ``indices`` or ``None`` for unit costs. Labels are
    stored once per distinct set: state ``i`` is labelled ``label_sets[label_of[i]]``, so a
    product with a DFA needs one DFA step per (DFA state, distinct label), not per cell.

    A state is addressed by a *key*: its name when ``names`` is given (graphs), else its
    ``(row, col)`` cell when ``cells`` is given (grids), else its index. Construct with keywords
    only; arrays are copied, validated and made read-only.
    """

    indptr: npt.NDArray[np.int64]
    indices: npt.NDArray[np.int64]
    weights: npt.NDArray[np.float64] | None
    label_sets: tuple[frozenset[str], ...]
    label_of: npt.NDArray[np.int64]
    names: tuple[Hashable, ...] | None
    cells: npt.NDArray[np.int64] | None
    shape: tuple[int, int] | None

    def __init__(
        self,
        *,
        indptr: npt.ArrayLike,
        indices: npt.ArrayLike,
        labels: Sequence[Iterable[str]],
        weights: npt.ArrayLike | None = None,
        names: Sequence[Hashable] | None = None,
        cells: npt.ArrayLike | None = None,
        shape: tuple[int, int] | None = None,
    ) -> None:
        n = len(labels)
        ptr, idx = _edges(indptr, indices, n)
        w = None if weights is None else _weights(weights, idx.size)
        label_sets, label_of = _label_table(labels)
        name_tuple = None if names is None else _names(names, n)
        cell_arr = None if cells is None else _cells(cells, n)
        object.__setattr__(self, "indptr", ptr)
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "label_sets", label_sets)
        object.__setattr__(self, "label_of", label_of)
        object.__setattr__(self, "names", name_tuple)
        object.__setattr__(self, "cells", cell_arr)
        object.__setattr__(self, "shape", None if shape is None else (int(shape[0]), int(shape[1])))
        # Key -> index lookup, built once (frozen value, so it never goes stale).
        if name_tuple is not None:
            lookup: dict[Any, int] = {k: i for i, k in enumerate(name_tuple)}
        elif cell_arr is not None:
            lookup = {(int(r), int(c)): i for i, (r, c) in enumerate(cell_arr.tolist())}
        else:
            lookup = {}
        object.__setattr__(self, "_lookup", lookup)

    # -- constructors -----------------------------------------------------------------------
    @staticmethod
    def from_grid(grid: Grid, known: npt.NDArray[np.bool_] | None = None) -> TransitionSystem:
        """The 4-connected free cells of a grid (restricted to ``known`` cells when given).

        States are numbered in row-major order; successors are listed in MOVES order (N, S, W,
        E), which fixes tie-breaking between equally short paths.
        """
        return TransitionSystem.from_mask(grid.free, grid.labels, known)

    @staticmethod
    def from_mask(
        free: npt.NDArray[np.bool_],
        labels: npt.NDArray[np.object_],
        known: npt.NDArray[np.bool_] | None = None,
    ) -> TransitionSystem:
        """Like ``from_grid`` from a boolean free mask and an object array of label sets."""
        mask = np.asarray(free, dtype=bool)
        if mask.ndim != 2:
            raise TransitionSystemError(f"the free mask must be 2-D, got shape {mask.shape}")
        if known is not None:
            known_arr = np.asarray(known, dtype=bool)
            if known_arr.shape != mask.shape:
                raise TransitionSystemError(
                    f"known mask has shape {known_arr.shape}; expected the grid's {mask.shape}"
                )
            mask = mask & known_arr
        rows, cols = mask.shape
        ids = -np.ones((rows + 2, cols + 2), dtype=np.int64)  # padded: borders are walls
        cells = np.argwhere(mask)
        n = cells.shape[0]
        ids[cells[:, 0] + 1, cells[:, 1] + 1] = np.arange(n)
        nbrs = np.stack(
            [ids[cells[:, 0] + 1 + dr, cells[:, 1] + 1 + dc] for dr, dc in MOVES.values()],
            axis=1,
        )
        valid = nbrs >= 0
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(valid.sum(axis=1), out=indptr[1:])
        indices = nbrs[valid]  # row-major over (state, move): MOVES order per state
        cell_labels = [labels[r, c] for r, c in cells.tolist()]
        return TransitionSystem(
            indptr=indptr, indices=indices, labels=cell_labels, cells=cells, shape=(rows, cols)
        )

    @staticmethod
    def from_graph(
        g: Any, labels: str = "labels", weight: str | None = "weight"
    ) -> TransitionSystem:
        """A networkx Graph (edges both ways) or DiGraph; states are its nodes in node order.

        The node attribute ``labels`` is an iterable of proposition names (a plain string counts
        as one name). When some edge carries the attribute ``weight`` the system is weighted and
        edges without it weigh 1 (networkx's convention); otherwise costs are unit moves.
        """
        if g.is_multigraph():
            raise TransitionSystemError(
                "a multigraph has parallel edges; expected a networkx Graph or DiGraph"
            )
        nodes = list(g.nodes)
        index = {v: i for i, v in enumerate(nodes)}
        node_labels = []
        for v in nodes:
            raw = g.nodes[v].get(labels, ())
            node_labels.append((raw,) if isinstance(raw, str) else tuple(raw))
        weighted = weight is not None and any(weight in d for _, _, d in g.edges(data=True))
        indptr = [0]
        indices: list[int] = []
        weights: list[float] = []
        for v in nodes:
            # g.adj gives both directions for an undirected Graph and successors for a DiGraph.
            for u, data in g.adj[v].items():
                indices.append(index[u])
                if weighted:
                    weights.append(float(data.get(weight, 1.0)))
            indptr.append(len(indices))
        return TransitionSystem(
            indptr=indptr,
            indices=indices,
            labels=node_labels,
            weights=weights if weighted else None,
            names=nodes,
        )

    # -- queries ----------------------------------------------------------------------------
    @property
    def num_states(self) -> int:
        return int(self.label_of.size)

    @property
    def num_edges(self) -> int:
        return int(self.indices.size)

    @property
    def weighted(self) -> bool:
        return self.weights is not None

    def labels(self, i: int) -> frozenset[str]:
        return self.label_sets[int(self.label_of[i])]

    def successors(self, i: int) -> list[int]:
        out: list[int] = self.indices[self.indptr[i] : self.indptr[i + 1]].tolist()
        return out

    def key(self, i: int) -> Any:
        """The user-facing key of state ``i``: its name, its (row, col) cell, or ``i``."""
        if self.names is not None:
            return self.names[i]
        if self.cells is not None:
            r, c = self.cells[i]
            return (int(r), int(c))
        return int(i)

    def index(self, key: Any) -> int:
        """The index of the state with this key; unknown keys raise TransitionSystemError."""
        if self.names is None and self.cells is None:
            if isinstance(key, (int, np.integer)) and 0 <= int(key) < self.num_states:
                return int(key)
            raise TransitionSystemError(f"state {key!r} is not in 0..{self.num_states - 1}")
        lookup: dict[Any, int] = self.__dict__["_lookup"]
        try:
            probe = tuple(int(x) for x in key) if self.names is None else key
            return lookup[probe]
        except (KeyError, TypeError, ValueError):
            what = "a free (known) cell" if self.names is None else "a node of the graph"
            raise TransitionSystemError(f"state {key!r} is not {what}") from None

    def __repr__(self) -> str:
        kind = "weighted" if self.weighted else "unit-cost"
        return f"TransitionSystem(states={self.num_states}, edges={self.num_edges}, {kind})"


# -- the constructor's checks, one part each (arrays come back copied and read-only) ---------


def _edges(
    indptr: npt.ArrayLike, indices: npt.ArrayLike, n: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """The CSR arrays of ``n`` states: rising pointers, edges inside, no edge twice."""
    ptr = np.array(indptr, dtype=np.int64, copy=True)
    idx = np.array(indices, dtype=np.int64, copy=True).reshape(-1)
    if ptr.ndim != 1 or ptr.size != n + 1:
        raise TransitionSystemError(
            f"indptr has {ptr.size} entries; expected {n + 1} for {n} labelled states"
        )
    if ptr[0] != 0 or ptr[-1] != idx.size or np.any(np.diff(ptr) < 0):
        raise TransitionSystemError(
            f"indptr must rise from 0 to len(indices) = {idx.size}; got {ptr.tolist()[:8]}..."
        )
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise TransitionSystemError(f"an edge points outside the states 0..{n - 1}")
    if idx.size:
        # Parallel edges would make product rows ambiguous (and scipy would add weights).
        src = np.repeat(np.arange(n, dtype=np.int64), np.diff(ptr))
        pairs = np.sort(src * n + idx)
        dup = np.flatnonzero(pairs[1:] == pairs[:-1])
        if dup.size:
            a, b = divmod(int(pairs[dup[0]]), n)
            raise TransitionSystemError(f"edge {a} -> {b} is given twice")
    ptr.setflags(write=False)
    idx.setflags(write=False)
    return ptr, idx


def _weights(weights: npt.ArrayLike, edges: int) -> npt.NDArray[np.float64]:
    """One finite, positive weight per edge."""
    w = np.array(weights, dtype=np.float64, copy=True).reshape(-1)
    if w.size != edges:
        raise TransitionSystemError(
            f"{w.size} weights for {edges} edges; expected one weight per edge"
        )
    # Zero weights would vanish from scipy's sparse graphs, negative ones break Dijkstra.
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise TransitionSystemError("edge weights must be finite and > 0")
    w.setflags(write=False)
    return w


def _label_table(
    labels: Sequence[Iterable[str]],
) -> tuple[tuple[frozenset[str], ...], npt.NDArray[np.int64]]:
    """Distinct label sets in first-seen order, and one small integer per state."""
    sets: dict[frozenset[str], int] = {}
    label_of = np.empty(len(labels), dtype=np.int64)
    for i, raw in enumerate(labels):
        if isinstance(raw, str):
            raise TransitionSystemError(
                f"labels of state {i} is the string {raw!r}; expected a set of names"
            )
        key = frozenset(raw)
        label_of[i] = sets.setdefault(key, len(sets))
    label_of.setflags(write=False)
    return tuple(sets), label_of


def _names(names: Sequence[Hashable], n: int) -> tuple[Hashable, ...]:
    name_tuple = tuple(names)
    if len(name_tuple) != n:
        raise TransitionSystemError(f"{len(name_tuple)} names for {n} states")
    if len(set(name_tuple)) != n:
        raise TransitionSystemError("state names must be distinct")
    return name_tuple


def _cells(cells: npt.ArrayLike, n: int) -> npt.NDArray[np.int64]:
    cell_arr = np.array(cells, dtype=np.int64, copy=True).reshape(-1, 2)
    if cell_arr.shape[0] != n:
        raise TransitionSystemError(f"{cell_arr.shape[0]} cells for {n} states")
    cell_arr.setflags(write=False)
    return cell_arr
