"""Doors: seeded continuous-time two-state Markov chains and the one-way walls they put up."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from tlswarm.core.grid import Cell, Grid
from tlswarm.sim.streams import sim_stream

# Door chains draw from SeedSequence(seed, spawn_key=(SIM_STREAM, DOORS_KEY, k)) for door k (in
# name order). Robot i's streams are (SIM_STREAM, i, source); robot ids are [[robot]] indices,
# far below DOORS_KEY, so the doors never share a stream with a robot and a run without doors
# draws exactly what it drew before doors existed.
DOORS_KEY = 1_000_000_000
SECONDS_PER_MINUTE = 60.0
# A closed door lets through a body that already overlaps the door's cells by more than this
# (cells): a body stopped at the door by its wall overlaps by at most pymunk's slop (0.002).
INSIDE_MARGIN = 0.05


@dataclass(frozen=True, kw_only=True)
class DoorSpec:
    """A door: its name, the cells it guards (a corridor), rates per minute, initial state.

    ``open_rate`` is closed -> open, ``close_rate`` open -> closed, per minute of simulated
    time (the DICE model's unit, docs/dice.md). Obs reports a door at ``cells[0]``.
    """

    name: str
    cells: tuple[Cell, ...]
    open_rate: float
    close_rate: float
    open: bool = True

    def __post_init__(self) -> None:
        if not self.cells:
            raise ValueError(f"door {self.name}: expected at least one cell")
        for rate in (self.open_rate, self.close_rate):
            if not (math.isfinite(rate) and rate > 0):
                raise ValueError(f"door {self.name}: rates must be finite and > 0, got {rate}")

    @property
    def open_fraction(self) -> float:
        """Long-run fraction of time open: open_rate / (open_rate + close_rate)."""
        return self.open_rate / (self.open_rate + self.close_rate)


def door_generator(seed: int, index: int) -> np.random.Generator:
    """The generator of the ``index``-th door (name order) of a run with ``seed``."""
    return sim_stream(seed, DOORS_KEY, index)


class DoorChain:
    """Every door's exact two-state chain: exponential holding times, advanced to a time.

    Each door has its own generator and draws one exponential per switch, so the switch times
    are exact (not per-tick Bernoulli) and adding a door never changes another door's times.
    """

    def __init__(self, specs: Sequence[DoorSpec], seed: int) -> None:
        self.specs = tuple(specs)
        self._rng = [door_generator(seed, k) for k in range(len(self.specs))]
        self._open = [s.open for s in self.specs]
        self._next = [self._hold(k) for k in range(len(self.specs))]
        self._time = 0.0
        self.switches: list[tuple[float, str, bool]] = []  # (minute, door, now open)

    def _hold(self, k: int, since: float = 0.0) -> float:
        spec = self.specs[k]
        rate = spec.close_rate if self._open[k] else spec.open_rate
        return since + float(self._rng[k].exponential(1.0 / rate))

    def advance(self, minutes: float) -> tuple[bool, ...]:
        """Open flags (door order) at time ``minutes``; time never goes back."""
        if minutes < self._time:
            raise ValueError(f"DoorChain.advance({minutes}) after {self._time}")
        self._time = minutes
        for k, spec in enumerate(self.specs):
            while self._next[k] <= minutes:
                at = self._next[k]
                self._open[k] = not self._open[k]
                self.switches.append((at, spec.name, self._open[k]))
                self._next[k] = self._hold(k, at)
        return tuple(self._open)

    @property
    def state(self) -> tuple[bool, ...]:
        return tuple(self._open)


def door_edges(grid: Grid, cells: Iterable[Cell]) -> list[tuple[Cell, Cell]]:
    """The lattice edges between the door's cells and free cells outside it (its mouths).

    As ``((row, col), (row, col))`` lattice points, in a fixed order (cells in the given order,
    neighbours N, S, W, E), so the shapes are added in the same order in every run.
    """
    inside = set(cells)
    out: list[tuple[Cell, Cell]] = []
    for r, c in cells:
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            n = (r + dr, c + dc)
            if n in inside or not grid.in_bounds(n) or not grid.is_free(n):
                continue
            if dr == -1:
                out.append(((r, c), (r, c + 1)))
            elif dr == 1:
                out.append(((r + 1, c), (r + 1, c + 1)))
            elif dc == -1:
                out.append(((r, c), (r + 1, c)))
            else:
                out.append(((r, c + 1), (r + 1, c + 1)))
    return out


def overlaps(cells: Iterable[Cell], x: float, y: float, radius: float) -> bool:
    """Whether a disc (cell units) reaches more than INSIDE_MARGIN into one of the cells."""
    reach = radius - INSIDE_MARGIN
    for r, c in cells:
        dx = max(c - x, 0.0, x - (c + 1))
        dy = max(r - y, 0.0, y - (r + 1))
        if dx * dx + dy * dy < reach * reach:
            return True
    return False
