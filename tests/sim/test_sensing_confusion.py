"""The simulator's sensor under a confusion table (issue 16 part 3): one class drawn per cell from
the row of its true class, own cell exact, other labels exact, two-class table = today's bits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tlswarm.core.grid import Grid
from tlswarm.core.scenario import Confusion
from tlswarm.sim.sensing import SensingSpec, Sensor

GRID = Grid.parse(
    "#######\n#b.x..#\n#..v.k#\n#######", {"b": "base", "x": "exit", "v": "void", "k": "key"}
)
CLASSES = ("base", "exit", "void", "none")
MATRIX = (
    (0.9, 0.0, 0.0, 0.1),
    (0.05, 0.7, 0.1, 0.15),
    (0.0, 0.2, 0.75, 0.05),
    (0.02, 0.08, 0.1, 0.8),
)
CONFUSION = Confusion(classes=CLASSES, matrix=MATRIX)


def wilson(successes: int, n: int, z: float) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion."""
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def test_frequencies_follow_the_table_rows() -> None:
    """Over many seeded draws, every (true class, reported class) frequency lies inside its
    binomial interval (z = 4.4: all 16 cells together fail by chance with p < 1e-4)."""
    sensor = Sensor(GRID, SensingSpec(range=3, confusion=CONFUSION))
    rng = np.random.default_rng(20240516)
    at = (1, 2)
    truth = {v: CONFUSION.class_of(GRID.labels_at(v)) for v in sensor.visible(at) if GRID.free[v]}
    assert set(truth.values()) == set(CLASSES)  # every row is exercised
    counts = {(t, o): 0 for t in CLASSES for o in CLASSES}
    per_class = dict.fromkeys(CLASSES, 0)
    n = 6000
    for _ in range(n):
        for r in sensor.read(at, rng):
            if not r.free or tuple(r.cell) == at:
                continue
            seen = [x for x in r.labels if x in CLASSES]
            assert len(seen) <= 1
            counts[(truth[r.cell], seen[0] if seen else "none")] += 1
            per_class[truth[r.cell]] += 1
    for (t, o), k in counts.items():
        lo, hi = wilson(k, per_class[t], 4.4)
        assert lo <= CONFUSION.p(t, o) <= hi, (t, o, k, per_class[t])


def test_own_cell_and_other_labels_are_exact_and_one_uniform_per_free_cell() -> None:
    sensor = Sensor(GRID, SensingSpec(range=2, confusion=CONFUSION))
    at = (1, 3)  # the exit cell
    rng = np.random.default_rng(3)
    twin = np.random.default_rng(3)
    free_seen = sum(1 for v in sensor.visible(at) if GRID.free[v])
    for _ in range(200):
        out = sensor.read(at, rng)
        twin.random(free_seen)
        own = next(r for r in out if tuple(r.cell) == at)
        assert own.labels == ("exit",)
        key = (
            next(r for r in out if tuple(r.cell) == (2, 5))
            if (2, 5) in sensor.visible(at)
            else None
        )
        if key is not None:
            assert "key" in key.labels  # "key" is no class: read exactly
        walls = [r for r in out if not r.free]
        assert all(r.labels == () for r in walls)
        assert [r.cell for r in out] == sorted(r.cell for r in out)
    assert rng.random() == twin.random()  # the stream use is one uniform per visible free cell


@pytest.mark.parametrize(("fp", "fn"), [(0.1, 0.2), (0.3, 0.0), (0.0, 0.45)])
def test_the_two_class_table_draws_todays_bits_exactly(fp: float, fn: float) -> None:
    """One label: the table {x: 1-fn | fn, none: fp | 1-fp} reads byte for byte what the
    per-label false-positive/false-negative bits read, from the same stream."""
    grid = Grid.parse("#######\n#..x..#\n#.x...#\n#######", {"x": "exit"})
    bits = Sensor(grid, SensingSpec(range=3, false_positive=fp, false_negative=fn))
    table = Sensor(grid, SensingSpec(range=3, confusion=Confusion.two_class("exit", fp, fn)))
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    for tick in range(300):
        at = grid.free_cells()[tick % len(grid.free_cells())]
        assert bits.read(at, a) == table.read(at, b)


def test_spec_of_a_scenario_and_exactness() -> None:
    identity = Confusion(classes=("exit", "none"), matrix=((1.0, 0.0), (0.0, 1.0)))
    assert SensingSpec(confusion=identity).exact
    assert not SensingSpec(confusion=CONFUSION).exact
    grid_sensor = Sensor(GRID, SensingSpec(range=2, confusion=identity))
    rng = np.random.default_rng(0)
    assert grid_sensor.read((1, 1), rng) == grid_sensor.exact((1, 1))
