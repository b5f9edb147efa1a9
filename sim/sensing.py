"""Sensing: cells in range and line of sight with noisy labels, and radio neighbours."""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar, cast

import numpy as np

from tlswarm.core.grid import Cell, Grid
from tlswarm.core.grid import line_of_sight as _line_of_sight
from tlswarm.core.scenario import Confusion, Sensing
from tlswarm.wire.messages import Reading

T = TypeVar("T")
_DEFAULTS: dict[type, dict[str, Any]] = {}


def unchecked(cls: type[T], **fields: Any) -> T:
    """A wire record built without its field-by-field validation (the hot path of the sim).

    Only for values the sim builds itself with exactly the normalised types (tuples, ints,
    floats, str); the tests check that the validating constructor gives an equal record.
    """
    record = object.__new__(cls)
    defaults = _DEFAULTS.get(cls)
    if defaults is None:
        defaults = _DEFAULTS[cls] = {
            f.name: f.default
            for f in dataclasses.fields(cast("type[Any]", cls))  # T is a wire record class
            if f.default is not dataclasses.MISSING
        }
    for name, value in defaults.items():  # defaults first: a field added later is never unset
        object.__setattr__(record, name, value)
    for name, value in fields.items():
        object.__setattr__(record, name, value)
    return record


@dataclass(frozen=True, kw_only=True)
class SensingSpec:
    """The sensor: range in cells (Euclidean between cell centres) and per-label error rates.

    ``false_positive`` is P(a label the cell lacks is reported), ``false_negative`` is P(a label
    the cell holds is not reported), each drawn independently per cell, label and tick. 0 = exact.
    ``confusion``, when given, replaces both: each cell emits one observation class (its one
    label among the table's classes, or "none") and the reported class is drawn from that row
    (``core.scenario.Confusion``); labels outside the table are read exactly.
    """

    range: int = 2
    false_positive: float = 0.0
    false_negative: float = 0.0
    confusion: Confusion | None = None

    @classmethod
    def of(cls, sensing: Sensing) -> SensingSpec:
        """The sensor a scenario's ``[sensing]`` table describes."""
        return cls(
            range=int(sensing.range),
            false_positive=float(sensing.false_positive),
            false_negative=float(sensing.false_negative),
            confusion=sensing.confusion,
        )

    def __post_init__(self) -> None:
        if isinstance(self.range, bool) or not isinstance(self.range, int) or self.range < 0:
            raise ValueError(f"sensing range must be an integer >= 0, got {self.range!r}")
        for name in ("false_positive", "false_negative"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"sensing {name} must lie in [0, 1], got {value!r}")

    @property
    def exact(self) -> bool:
        if self.confusion is not None:
            return self.confusion.exact
        return self.false_positive == 0.0 and self.false_negative == 0.0


def line_of_sight(grid: Grid, a: Cell, b: Cell) -> bool:
    """``agents.planning.grid.line_of_sight`` on the grid's walls (the rule is documented there)."""
    return _line_of_sight(grid.free, a, b)


class Sensor:
    """The sensor over one static map; visible sets and exact readings are cached per cell.

    ``propositions`` is the label universe that false positives draw from (default: every label
    on the map), in sorted order so the draws are aligned with a fixed column per label.
    """

    def __init__(
        self, grid: Grid, spec: SensingSpec, propositions: Sequence[str] | None = None
    ) -> None:
        self.grid = grid
        self.spec = spec
        names = grid.propositions() if propositions is None else propositions
        self.propositions: tuple[str, ...] = tuple(sorted(set(names)))
        self._visible: dict[Cell, tuple[Cell, ...]] = {}
        self._exact: dict[Cell, tuple[Reading, ...]] = {}
        self._noisy: dict[Cell, tuple[tuple[Cell, ...], tuple[Reading, ...], np.ndarray]] = {}
        self._classes: dict[Cell, tuple[tuple[Any, ...], tuple[Reading, ...]]] = {}
        self._offsets = tuple(
            (dr, dc)
            for dr in range(-spec.range, spec.range + 1)
            for dc in range(-spec.range, spec.range + 1)
            if dr * dr + dc * dc <= spec.range * spec.range
        )

    def visible(self, cell: Cell) -> tuple[Cell, ...]:
        """Cells within range and line of sight of ``cell`` (itself included), row-major."""
        got = self._visible.get(cell)
        if got is None:
            r, c = cell
            got = tuple(
                (r + dr, c + dc)
                for dr, dc in self._offsets
                if self.grid.in_bounds((r + dr, c + dc))
                and line_of_sight(self.grid, cell, (r + dr, c + dc))
            )
            self._visible[cell] = got
        return got

    def exact(self, cell: Cell) -> tuple[Reading, ...]:
        """The noise-free readings from ``cell``: free/wall and the true labels (sorted)."""
        got = self._exact.get(cell)
        if got is None:
            grid = self.grid
            got = tuple(
                Reading(cell=v, free=bool(grid.free[v]), labels=tuple(sorted(grid.labels_at(v))))
                for v in self.visible(cell)
            )
            self._exact[cell] = got
        return got

    def read(self, cell: Cell, rng: np.random.Generator) -> tuple[Reading, ...]:
        """The readings from ``cell`` this tick; noise from ``rng`` unless the sensor is exact.

        With noise, exactly one uniform is drawn per (visible free cell, label of the universe)
        in row-major cell order and sorted label order, so the stream use is fixed by the cell.
        The robot's own cell is read exactly (the noise applies from distance 1 on).
        """
        if self.spec.exact:
            return self.exact(cell)
        if self.spec.confusion is not None:
            return self._read_classes(cell, self.spec.confusion, rng)
        if not self.propositions:
            return self.exact(cell)
        entry = self._noisy.get(cell)
        if entry is None:
            readings = self.exact(cell)
            free_cells = tuple(x.cell for x in readings if x.free)
            walls = tuple(x for x in readings if not x.free)
            has = np.array(
                [[p in self.grid.labels_at(v) for p in self.propositions] for v in free_cells],
                dtype=bool,
            ).reshape(len(free_cells), len(self.propositions))
            entry = (free_cells, walls, has)
            self._noisy[cell] = entry
        free_cells, walls, has = entry
        u = rng.random(has.shape)
        reported = np.where(has, u >= self.spec.false_negative, u < self.spec.false_positive)
        # The robot's own cell reads exactly (its labels make the DFA state observable,
        # DESIGN.md §5 "MOMDP"); its uniforms are still drawn, so the stream use is unchanged.
        own = free_cells.index(cell) if cell in free_cells else -1
        if own >= 0:
            reported[own] = has[own]
        props = self.propositions
        out = [
            unchecked(
                Reading, cell=v, free=True, labels=tuple(props[j] for j in np.flatnonzero(row))
            )
            for v, row in zip(free_cells, reported, strict=True)
        ]
        out.extend(walls)
        out.sort(key=lambda x: x.cell)
        return tuple(out)

    def _read_classes(
        self, cell: Cell, confusion: Confusion, rng: np.random.Generator
    ) -> tuple[Reading, ...]:
        """Readings under a confusion table: one uniform per visible free cell (row-major),
        which picks the reported class from the row of the cell's true class (errors first,
        the true class last: ``Confusion.draw_order``). The own cell reads exactly, its
        uniform still drawn; labels that are no class of the table are read exactly."""
        entry = self._classes.get(cell)
        if entry is None:
            readings = self.exact(cell)
            classes = set(confusion.classes)
            found: list[tuple[Reading, tuple[str, ...], tuple[int, ...], Any]] = []
            for x in readings:
                if not x.free:
                    continue
                rest = tuple(sorted(set(x.labels) - classes))
                order, cum = confusion.draw_order(confusion.class_of(frozenset(x.labels)))
                found.append((x, rest, order, np.array(cum)))
            entry = (tuple(found), tuple(x for x in readings if not x.free))
            self._classes[cell] = entry
        cells, walls = entry
        u = rng.random(len(cells))
        names = confusion.classes
        out = []
        for (exact, rest, order, cum), ui in zip(cells, u, strict=True):
            if exact.cell == cell:
                out.append(exact)
                continue
            # side="right": u == cum[j] belongs to the next class, as u < fp does today.
            j = min(int(np.searchsorted(cum, ui, side="right")), len(order) - 1)
            seen = names[order[j]]
            labels = rest if seen == names[-1] else tuple(sorted((*rest, seen)))
            out.append(unchecked(Reading, cell=exact.cell, free=True, labels=labels))
        out.extend(walls)
        out.sort(key=lambda x: x.cell)
        return tuple(out)


def neighbours(
    cells: Mapping[int, Cell],
    comm_range: Mapping[int, float],
    failed: Collection[int] = (),
) -> dict[int, tuple[int, ...]]:
    """Radio neighbours of every robot in ``cells``, sorted ids; failed robots have none.

    ``j`` is a neighbour of ``i`` iff the Euclidean distance between their cells is at most
    ``min(comm_range[i], comm_range[j])``: symmetric, so no robot waits on a one-way link. Walls
    do not block the radio.
    """
    out: dict[int, tuple[int, ...]] = {i: () for i in cells}
    ids = sorted(i for i in cells if i not in failed)
    if len(ids) < 2:
        return out
    pos = np.array([cells[i] for i in ids], dtype=np.int64)
    reach = np.array([comm_range[i] for i in ids], dtype=float)
    d2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(axis=2)
    lim = np.minimum(reach[:, None], reach[None, :])
    near = d2 <= lim * lim  # exact: d2 is an integer, lim*lim a float (inf stays inf)
    np.fill_diagonal(near, False)
    for a, i in enumerate(ids):
        out[i] = tuple(ids[b] for b in np.flatnonzero(near[a]))
    return out
