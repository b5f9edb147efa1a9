"""The DICE map as grid cells: each cell's region, the doors' cells, routes between regions."""

from __future__ import annotations

import argparse
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

from tlswarm.agents.ctmdp import dice
from tlswarm.core.grid import Cell

# Geometry (docs/dice.md): an intersection is a plus of 1 centre cell and one arm cell per
# corridor it joins, so crossing it from a corridor to another takes 3 moves; a corridor joining
# two intersections has CORRIDOR cells, twice the crossing; a dead-end corridor (room) has ROOM
# cells and is driven to its end and back (2 * ROOM - 1 moves). Intersection centres sit on
# two rows, SPACING columns apart.
CORRIDOR = 6
ROOM = 3
SPACING = CORRIDOR + 3
TOP_ROW = 1 + ROOM + 1  # rows 0 (wall), 1..ROOM (rooms), ROOM + 1 (arms), then the centres
BOTTOM_ROW = TOP_ROW + CORRIDOR + 3
ROWS = BOTTOM_ROW + 1 + ROOM + 1 + 1
COLS = 2 + 4 * SPACING + 3
ROOM_LETTERS = {"C14": "a", "C15": "b"}  # map letters of the destination rooms
LETTER_LABELS = {"a": "DA", "b": "DB"}


def centre_of(intersection: str) -> Cell:
    k = int(intersection[1:]) - 1
    row = TOP_ROW if k < 5 else BOTTOM_ROW
    return (row, 2 + SPACING * (k % 5))


@dataclass(frozen=True, eq=False)
class DiceLayout:
    """The cells of every region, in order (a corridor from its first end, a room from its
    intersection), each free cell's region, and the map text."""

    cells: Mapping[str, tuple[Cell, ...]]
    region_of: Mapping[Cell, str]
    text: str

    def centre(self, intersection: str) -> Cell:
        return centre_of(intersection)

    def far_end(self, room: str) -> Cell:
        return self.cells[room][-1]

    def door_cells(self, door: str) -> tuple[Cell, ...]:
        """A door guards the whole corridor it sits in (dice.DOORS), mouth cell first."""
        return self.cells[dice.DOORS[door][0]]


def _line(a: Cell, b: Cell) -> list[Cell]:
    """Cells strictly between two cells on one row or column, from a towards b."""
    (r0, c0), (r1, c1) = a, b
    if r0 == r1:
        step = 1 if c1 > c0 else -1
        return [(r0, c) for c in range(c0 + step, c1, step)]
    step = 1 if r1 > r0 else -1
    return [(r, c0) for r in range(r0 + step, r1, step)]


def build_layout() -> DiceLayout:
    cells: dict[str, list[Cell]] = {i: [centre_of(i)] for i in dice.INTERSECTIONS}
    for name, ends in dice.CORRIDORS.items():
        a = centre_of(ends[0])
        if len(ends) == 2:
            between = _line(a, centre_of(ends[1]))  # arm, CORRIDOR cells, arm
            arm_a, inner, arm_b = between[0], between[1:-1], between[-1]
            cells[ends[0]].append(arm_a)
            cells[ends[1]].append(arm_b)
        else:  # a room: north of a top intersection, south of a bottom one
            up = -1 if a[0] == TOP_ROW else 1
            arm_a = (a[0] + up, a[1])
            inner = [(a[0] + up * (2 + k), a[1]) for k in range(ROOM)]
            cells[ends[0]].append(arm_a)
        cells[name] = inner
    region_of = {c: region for region, cs in cells.items() for c in cs}
    rows = []
    for r in range(ROWS):
        line = []
        for c in range(COLS):
            region = region_of.get((r, c))
            line.append("#" if region is None else ROOM_LETTERS.get(region, "."))
        rows.append("".join(line))
    frozen = {k: tuple(v) for k, v in cells.items()}
    return DiceLayout(
        cells=MappingProxyType(frozen),
        region_of=MappingProxyType(region_of),
        text="\n".join(rows),
    )


LAYOUT = build_layout()


def route(
    layout: DiceLayout, start: Cell, allowed: Iterable[Cell], goals: Iterable[Cell]
) -> tuple[Cell, ...]:
    """A shortest 4-connected path from ``start`` through ``allowed`` cells to the nearest goal
    (start first; neighbours tried N, S, W, E, so ties break the same way every run); () if
    none."""
    allowed = set(allowed) | {start}
    goals = set(goals)
    prev: dict[Cell, Cell | None] = {start: None}
    todo = deque([start])
    while todo:
        cell = todo.popleft()
        if cell in goals:
            out = [cell]
            back = prev[cell]
            while back is not None:
                out.append(back)
                back = prev[back]
            return tuple(reversed(out))
        r, c = cell
        for n in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if n in allowed and n not in prev:
                prev[n] = cell
                todo.append(n)
    return ()


def check_world(
    free: Iterable[Cell],
    doors: Mapping[str, tuple[Cell, ...]],
    rates: Mapping[str, tuple[float, float]] | None = None,
) -> str | None:
    """Why a scenario's map and doors are not the DICE layout (None when they are).

    ``free``: the map's free cells; ``doors``: door name -> its cells; ``rates``: door name
    -> (open_rate, close_rate) per minute, which must be the model's (dice.DOORS).
    """
    free = set(free)
    want = set(LAYOUT.region_of)
    if free != want:
        extra = sorted(free - want)[:3]
        missing = sorted(want - free)[:3]
        return (
            f"the map is not the DICE layout (agents/ctmdp/dice_layout.py): free cells not in it "
            f"{[list(c) for c in extra]}, cells of it that are walls {[list(c) for c in missing]}"
        )
    for name, cs in doors.items():
        if name not in dice.DOORS:
            return f"door {name!r} is not a DICE door; expected one of {', '.join(dice.DOORS)}"
        if tuple(cs) != LAYOUT.door_cells(name):
            corridor = dice.DOORS[name][0]
            expected = [list(c) for c in LAYOUT.door_cells(name)]
            return f"door {name} guards corridor {corridor}: expected cells {expected}"
        if rates is not None and tuple(rates[name]) != dice.DOORS[name][1:]:
            return (
                f"door {name}: rates (open {rates[name][0]}, close {rates[name][1]}) per minute "
                f"differ from the DICE model's (open {dice.DOORS[name][1]}, close "
                f"{dice.DOORS[name][2]})"
            )
    return None


HEADER = """\
# DICE (seed chapter 3, docs/dice.md): one robot in our corridor/intersection/door map executes
# the policy synthesised for a CSL specification on the CTMDP of agents/ctmdp/dice.py, built
# for the doors of this world (the others of the model stay open).
# Time scaling: the CTMDP's unit is the minute. A move takes one control period of 20/3 s; an
# intersection (a plus: centre and arms) is crossed in 3 moves = 20 s = 1 / (3 per minute), a
# corridor of 6 cells in 6 moves = 40 s = 1 / (1.5 per minute), a room is driven to its end and
# back (5 moves = 33 s). Door rates are per minute of simulated time (as in dice.DOORS).
# Map and doors: agents/ctmdp/dice_layout.py (a = C14, destination A; b = C15, destination B);
# regenerate with `python -m tlswarm.agents.ctmdp.dice_layout`.
"""
CONTROL_PERIOD = "6.666666666666667"  # 20/3 s: TOML has no fractions


def scenario_toml(*, doors: Iterable[str], formula: str, seed: int, max_ticks: int) -> str:
    """A DICE scenario: the layout's map, the given doors, one robot at I6's centre."""
    quoted = formula.replace("'", "")
    if quoted != formula:
        raise ValueError(f"formula {formula!r}: a single quote cannot go in a TOML literal")
    start = list(centre_of(dice.START_REGION))
    return (
        f'{HEADER}[run]\nname = "dice"\nseed = {seed}\nmax_ticks = {max_ticks}\n'
        f"control_period = {CONTROL_PERIOD}\n\n"
        f'[world]\nmap = """\n{LAYOUT.text}\n"""\nknown = "all"\n\n'
        '[labels]\na = "DA"\nb = "DB"\n\n'
        "[sensing]\nrange = 1  # the DICE robot reads only its cell and the doors\n\n"
        f"[dice]\nformula = '{formula}'\n\n"
        f"{scenario_doors_toml(doors)}\n"
        f"[[robot]]\nstart = {start}  # the centre of {dice.START_REGION}, the model's start\n"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write the DICE scenario (examples/dice)")
    parser.add_argument("--out", default="examples/dice/dice.toml")
    parser.add_argument(
        "--nested",
        action="store_true",
        help="the nested task (NESTED_SPEC, examples/dice/dice_nested.toml)",
    )
    args = parser.parse_args(argv)
    if args.nested:
        text = nested_toml()
    else:
        text = scenario_toml(doors=dice.REDUCED_DOORS, formula=SPEC_3_1, seed=4, max_ticks=40)
    Path(args.out).write_text(text, encoding="utf-8")
    return 0


def nested_toml() -> str:
    """examples/dice/dice_nested.toml: NESTED_SPEC on the reduced model's doors."""
    return scenario_toml(
        doors=dice.REDUCED_DOORS, formula=NESTED_SPEC, seed=NESTED_SEED, max_ticks=NESTED_TICKS
    )


# Specification 3.1 (examples/dice/specs.csl): the example scenario's task.
SPEC_3_1 = 'Pmax=? [ ("S" | "R") U<=3 ("DA" | "DB") ]'
# A time-sequential task (docs/dice.md "Nested tasks"): reach destination B within 3 min
# through S or R regions, arriving where an extinguisher can be reached within 2 min avoiding
# U with probability >= 0.3; then go there, the clock reset on entering B (the reset event).
NESTED_SPEC = 'Pmax=? [ ("S" | "R") U<=3 ("DB" & P>=0.3 [ !"U" U<=2 "E" ]) ]'
# Its example: a seed whose run completes both phases; 3 + 2 min is 45 control periods.
NESTED_SEED = 1
NESTED_TICKS = 48


def scenario_doors_toml(doors: Iterable[str]) -> str:
    """The ``[doors.NAME]`` tables of the DICE doors (rates per minute from dice.DOORS)."""
    out = []
    for name in doors:
        corridor, to_open, to_close = dice.DOORS[name]
        cells = ", ".join(f"[{r}, {c}]" for r, c in LAYOUT.door_cells(name))
        out.append(
            f"[doors.{name}]  # corridor {corridor}\n"
            f"cells = [{cells}]\nopen_rate = {to_open}\nclose_rate = {to_close}\n"
        )
    return "\n".join(out)


if __name__ == "__main__":
    raise SystemExit(main())
