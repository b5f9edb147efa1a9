"""Sensing: line of sight against an exact rational oracle, range, label noise, radio links."""

from __future__ import annotations

import itertools
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tlswarm.core.grid import Grid
from tlswarm.sim.sensing import SensingSpec, Sensor, line_of_sight, neighbours


def oracle_los(grid: Grid, a, b) -> bool:
    """Independent oracle: sort the exact parameters where the segment between the centres
    crosses grid lines; the cell holding the midpoint of each piece is entered; at a parameter
    where a row line and a column line are crossed together (a corner) the two side cells are
    checked for a closed crack."""
    (r0, c0), (r1, c1) = a, b
    y0, x0 = Fraction(2 * r0 + 1, 2), Fraction(2 * c0 + 1, 2)
    dy, dx = r1 - r0, c1 - c0

    def wall(r, c):
        return not grid.is_free((r, c))

    ts = {Fraction(0), Fraction(1)}
    row_ts, col_ts = set(), set()
    if dy:
        for line in range(min(r0, r1) + 1, max(r0, r1) + 1):
            t = (line - y0) / dy
            ts.add(t)
            row_ts.add(t)
    if dx:
        for line in range(min(c0, c1) + 1, max(c0, c1) + 1):
            t = (line - x0) / dx
            ts.add(t)
            col_ts.add(t)
    ordered = sorted(ts)
    for t0, t1 in itertools.pairwise(ordered):
        m = (t0 + t1) / 2
        cell = (math.floor(y0 + m * dy), math.floor(x0 + m * dx))
        if cell not in (a, b) and wall(*cell):
            return False
    for t in row_ts & col_ts:
        # A lattice corner: the cell just before it and the two cells beside it.
        sr, sc = (1 if dy > 0 else -1), (1 if dx > 0 else -1)
        eps = Fraction(1, 10**6)
        br, bc = math.floor(y0 + (t - eps) * dy), math.floor(x0 + (t - eps) * dx)
        if wall(br + sr, bc) and wall(br, bc + sc):
            return False
    return True


maps = st.integers(3, 8).flatmap(
    lambda rows: st.integers(3, 8).flatmap(
        lambda cols: st.tuples(
            st.lists(
                st.lists(st.sampled_from("#..."), min_size=cols, max_size=cols),
                min_size=rows,
                max_size=rows,
            ),
            st.integers(0, rows - 1),
            st.integers(0, cols - 1),
            st.integers(0, rows - 1),
            st.integers(0, cols - 1),
        )
    )
)


@settings(max_examples=250, deadline=None)
@given(maps)
def test_line_of_sight_matches_the_rational_oracle_and_is_symmetric(case):
    rows, r0, c0, r1, c1 = case
    rows[r0][c0] = "."
    grid = Grid.parse("\n".join("".join(row) for row in rows))
    a, b = (r0, c0), (r1, c1)
    got = line_of_sight(grid, a, b)
    assert got == oracle_los(grid, a, b)
    if grid.is_free(b):
        assert got == line_of_sight(grid, b, a)


def test_a_wall_hides_the_cells_behind_it():
    grid = Grid.parse(
        """
#######
#.....#
#.#...#
#.....#
#######
"""
    )
    sensor = Sensor(grid, SensingSpec(range=3))
    seen = set(sensor.visible((2, 1)))
    assert (2, 2) in seen  # the wall itself is seen
    assert (2, 3) not in seen and (2, 4) not in seen  # straight behind it
    # The segment to (1, 3) crosses column line 2 at row 2.25, inside the wall: hidden; the
    # diagonal to (0, 3) only grazes the wall's corner: seen.
    assert (1, 3) not in seen and (3, 3) not in seen
    assert (1, 2) in seen and (0, 3) in seen and (4, 3) in seen


def test_diagonal_crack_between_two_walls_blocks_sight():
    grid = Grid.parse("####\n#.##\n##.#\n####")
    assert not line_of_sight(grid, (1, 1), (2, 2))
    open_corner = Grid.parse("####\n#..#\n##.#\n####")
    assert line_of_sight(open_corner, (1, 1), (2, 2))  # one wall beside the corner: seen


@pytest.mark.parametrize("rng_range", [0, 1, 2, 3, 5])
def test_range_in_an_open_map_is_the_euclidean_disc(rng_range):
    grid = Grid.parse("\n".join(["." * 13] * 13))
    sensor = Sensor(grid, SensingSpec(range=rng_range))
    seen = set(sensor.visible((6, 6)))
    disc = {
        (r, c) for r in range(13) for c in range(13) if (r - 6) ** 2 + (c - 6) ** 2 <= rng_range**2
    }
    assert seen == disc


def test_exact_readings_are_the_truth():
    grid = Grid.parse("#####\n#a.b#\n#.#.#\n#####", {"a": "sample", "b": "base"})
    sensor = Sensor(grid, SensingSpec(range=2))
    for reading in sensor.read((1, 1), np.random.default_rng(0)):
        assert reading.free == grid.is_free(reading.cell)
        assert set(reading.labels) == set(grid.labels_at(reading.cell))
    assert {r.cell for r in sensor.read((1, 1), np.random.default_rng(0))} == set(
        sensor.visible((1, 1))
    )


def test_label_noise_rates_are_within_binomial_bounds():
    fp, fn = 0.15, 0.25
    text = "#######\n#ab.ab#\n#.a.b.#\n#######"
    grid = Grid.parse(text)
    sensor = Sensor(grid, SensingSpec(range=5, false_positive=fp, false_negative=fn))
    rng = np.random.default_rng(123)
    pos = neg = false_pos = false_neg = 0
    for _ in range(400):
        for reading in sensor.read((1, 3), rng):
            if not reading.free:
                assert reading.labels == ()  # walls carry no labels, noise or not
                continue
            truth = grid.labels_at(reading.cell)
            for label in sensor.propositions:
                if label in truth:
                    pos += 1
                    false_neg += label not in reading.labels
                else:
                    neg += 1
                    false_pos += label in reading.labels
    for count, n, p in [(false_pos, neg, fp), (false_neg, pos, fn)]:
        sd = math.sqrt(n * p * (1 - p))
        assert abs(count - n * p) <= 5 * sd, (count, n, p)


def test_noise_draws_are_reproducible_and_use_the_given_generator():
    grid = Grid.parse("#####\n#a.b#\n#####")
    sensor = Sensor(grid, SensingSpec(range=2, false_positive=0.5, false_negative=0.5))
    one = [sensor.read((1, 2), np.random.default_rng(9)) for _ in range(3)]
    assert one[0] == one[1] == one[2]
    many = {sensor.read((1, 2), g) for g in [np.random.default_rng(s) for s in range(30)]}
    assert len(many) > 1


def test_bad_sensing_specs_are_refused():
    with pytest.raises(ValueError, match="range"):
        SensingSpec(range=-1)
    with pytest.raises(ValueError, match="false_positive"):
        SensingSpec(false_positive=1.5)


def brute_neighbours(cells, comm, failed):
    out = {}
    for i in cells:
        out[i] = tuple(
            sorted(
                j
                for j in cells
                if j != i
                and i not in failed
                and j not in failed
                and math.dist(cells[i], cells[j]) <= min(comm[i], comm[j])
            )
        )
    return out


@settings(max_examples=200, deadline=None)
@given(
    st.dictionaries(
        st.integers(0, 40),
        st.tuples(st.integers(0, 12), st.integers(0, 12), st.sampled_from([0, 1, 2, 2.5, 4, 9])),
        max_size=12,
    ),
    st.sets(st.integers(0, 40), max_size=4),
)
def test_neighbours_follow_the_min_range_rule_and_are_symmetric(robots, failed):
    cells = {i: (r, c) for i, (r, c, _) in robots.items()}
    comm = {i: float(k) for i, (_, _, k) in robots.items()}
    got = neighbours(cells, comm, failed)
    assert got == brute_neighbours(cells, comm, failed)
    for i, near in got.items():
        for j in near:
            assert i in got[j]


def test_neighbours_ignore_walls_and_include_the_range_boundary():
    cells = {0: (0, 0), 1: (3, 4), 2: (0, 6)}
    got = neighbours(cells, {0: 5.0, 1: 5.0, 2: 1.0})
    assert got == {0: (1,), 1: (0,), 2: ()}  # distance exactly 5 counts; 2 reaches no one
