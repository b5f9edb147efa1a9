"""`tlswarm plan`: a minimum-move path on a text map whose word satisfies an scLTL task."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import Cell, Grid, MapError

_START = re.compile(r"\s*(-?\d+)\s*,\s*(-?\d+)\s*\Z")


class PlanInputError(TlswarmError):
    """A `tlswarm plan` argument is unusable (map file, start cell)."""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "plan",
        help="shortest path on a text map whose word satisfies an scLTL task",
        description=(
            "Plan a minimum-move path on MAP from START whose word of labels (start cell "
            "included) is a good prefix of FORMULA. Map: '#' wall, '.' free, a lowercase "
            "letter = a free cell where the proposition of that name holds. Exit 0 when a path "
            "exists, 1 when none does, 2 for bad input."
        ),
    )
    p.add_argument("formula", metavar="FORMULA", help="the scLTL task, e.g. 'F (a & F b)'")
    p.add_argument("--map", required=True, metavar="FILE", help="the text map")
    p.add_argument("--start", required=True, metavar="ROW,COL", help="start cell (0-based)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def load_map(path: str) -> Grid:
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise PlanInputError(f"--map {path!r}: cannot read the file ({error.strerror})") from None
    except UnicodeDecodeError:
        raise PlanInputError(f"--map {path!r}: not a UTF-8 text file") from None
    try:
        grid = Grid.parse(text)
    except MapError as error:
        raise PlanInputError(f"--map {path!r}: {error}") from None
    # Grid.parse accepts any letter; formulas name propositions in lowercase (X, F, U are
    # operators), so an uppercase letter could never be referred to.
    for (r, c), ch in np.ndenumerate(grid.letters):
        if str(ch).isupper():
            raise PlanInputError(
                f"--map {path!r}: line {r + 1}, column {c + 1}: uppercase letter {ch!r}; "
                "expected a lowercase letter (a proposition name)"
            )
    return grid


def parse_start(text: str, grid: Grid) -> Cell:
    match = _START.match(text)
    if match is None:
        raise PlanInputError(f"--start {text!r}: expected ROW,COL (two integers, e.g. 1,2)")
    cell = (int(match.group(1)), int(match.group(2)))
    if not grid.in_bounds(cell):
        raise PlanInputError(
            f"--start {text!r}: outside the {grid.rows}x{grid.cols} map "
            f"(rows 0..{grid.rows - 1}, columns 0..{grid.cols - 1})"
        )
    if not grid.is_free(cell):
        raise PlanInputError(f"--start {text!r}: cell {list(cell)} is a wall; expected a free cell")
    return cell


def draw(grid: Grid, path: list[Cell]) -> str:
    """The map with the path drawn: '@' start, '*' path; labelled cells keep their letter."""
    rows = [list(line) for line in grid.to_text().splitlines()]
    for r, c in path[1:]:
        if rows[r][c] == ".":
            rows[r][c] = "*"
    if path:
        r, c = path[0]
        if rows[r][c] in ".*":
            rows[r][c] = "@"
    return "\n".join("".join(row) for row in rows)


def run(args: argparse.Namespace) -> int:
    # Imported here: every tlswarm command loads this module to register it, and only `plan`
    # needs the planner and the translator.
    from tlswarm.agents.logic.translate import to_dfa
    from tlswarm.agents.planning.product import plan
    from tlswarm.agents.planning.transition_system import TransitionSystem

    grid = load_map(args.map)
    start = parse_start(args.start, grid)
    dfa = to_dfa(args.formula)
    result = plan(TransitionSystem.from_grid(grid), dfa, start)
    path = [[int(r), int(c)] for r, c in result.path]
    if args.json:
        print(
            json.dumps(
                {"satisfiable": result.satisfiable, "cost": result.cost, "path": path},
                sort_keys=True,
            )
        )
    elif result.satisfiable:
        print(f"satisfiable: {result.cost} moves")
        print("path: " + " ".join(f"{r},{c}" for r, c in path))
        print(draw(grid, result.path))
    else:
        print(f"unsatisfiable: no path from {start[0]},{start[1]} satisfies {args.formula!r}")
        print(draw(grid, [start]))
    return 0 if result.satisfiable else 1
