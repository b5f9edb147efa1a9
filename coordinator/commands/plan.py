"""`tlswarm plan`: a minimum-move path on a text map whose word satisfies an scLTL task."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import TYPE_CHECKING

from tlswarm.coordinator.commands._args import (
    FORMULA_HELP,
    add_dfa_limits,
    dfa_limits,
    positive_int,
    print_json,
    read_formula,
)
from tlswarm.core.errors import TlswarmError

if TYPE_CHECKING:  # numpy and the planner are imported when the command runs (fast --help)
    from tlswarm.core.grid import Cell, Grid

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
    p.add_argument(
        "formula",
        metavar="FORMULA",
        nargs="?",
        help=f"the scLTL task, e.g. 'F (a & F b)'; {FORMULA_HELP}; with --scenario, default: "
        "the --robot's task",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--map", metavar="FILE", help="the text map")
    where.add_argument(
        "--scenario",
        metavar="S.toml",
        help="take the map and its [labels] from a scenario (and the start and task of --robot)",
    )
    p.add_argument(
        "--robot", type=int, default=0, metavar="ID", help="with --scenario: the robot (default 0)"
    )
    p.add_argument(
        "--start",
        metavar="ROW,COL",
        help="start cell (0-based); with --scenario, default: the robot's start",
    )
    add_dfa_limits(p)
    p.add_argument(
        "--max-product",
        type=positive_int,
        default=MAX_PRODUCT,
        metavar="N",
        help=f"refuse a search over more than N (cell, DFA state) pairs (default {MAX_PRODUCT})",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


# The product of map cells and DFA states that one search may build (README "Limits"):
# about 300 bytes a product state, so the default stays near 600 MB.
MAX_PRODUCT = 2_000_000


def load_map(path: str, max_cells: int | None = None) -> Grid:
    """The map of ``--map``: at most ``max_cells`` cells (default the scenarios' limit),
    checked on the text before it is parsed."""
    import numpy as np

    from tlswarm.core.grid import Grid, MapError
    from tlswarm.core.scenario import MAX_MAP_CELLS

    try:
        size = Path(path).stat().st_size
        limit = MAX_MAP_CELLS if max_cells is None else max_cells
        if size > 2 * MAX_MAP_CELLS:  # a cell is a byte, a row ends with one
            raise PlanInputError(
                f"--map {path!r}: the file has {size} bytes",
                expected=f"a map of at most {MAX_MAP_CELLS} cells",
            )
        text = Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise PlanInputError(f"--map {path!r}: cannot read the file ({error.strerror})") from None
    except UnicodeDecodeError:
        raise PlanInputError(f"--map {path!r}: not a UTF-8 text file") from None
    lines = text.strip("\n").split("\n")
    cells = len(lines) * max(map(len, lines))
    if cells > limit:
        raise PlanInputError(
            f"--map {path!r}: {len(lines)} rows x {max(map(len, lines))} columns = {cells} cells",
            expected=f"at most {limit} cells",
        )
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


def from_scenario(args: argparse.Namespace) -> tuple[Grid, Cell, str]:
    """The map (labels applied), the start and the task that ``--scenario`` gives."""
    from tlswarm.agents.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    ids = [r.id for r in scenario.robots]
    if args.robot not in ids:
        listed = ", ".join(map(str, ids)) or "none"
        raise PlanInputError(
            f"--robot {args.robot}: not a robot of {args.scenario}", expected=f"one of {listed}"
        )
    grid = scenario.grid
    start = parse_start(args.start, grid) if args.start else scenario.robots[args.robot].start
    if args.formula is not None:
        formula = read_formula(args.formula)
    else:
        task = scenario.task_of(args.robot)
        if task is None:
            raise PlanInputError(
                f"robot {args.robot} of {args.scenario} has no task of its own",
                expected="FORMULA",
            )
        formula = task
    return grid, start, formula


def run(args: argparse.Namespace) -> int:
    # Imported here: `plan --help` needs neither the planner nor the translator.
    from tlswarm.agents.logic.translate import to_dfa
    from tlswarm.agents.planning.product import plan
    from tlswarm.agents.planning.transition_system import TransitionSystem

    if args.scenario is not None:
        grid, start, formula = from_scenario(args)
    else:
        if args.formula is None or args.start is None:
            missing = "FORMULA" if args.formula is None else "--start"
            raise PlanInputError(f"{missing}: missing", expected="FORMULA and --start with --map")
        grid = load_map(args.map)
        start = parse_start(args.start, grid)
        formula = read_formula(args.formula)
    limits = dfa_limits(args)
    dfa = to_dfa(
        formula, max_states=limits["max_states"], max_propositions=limits["max_propositions"]
    )
    product = grid.rows * grid.cols * dfa.num_states
    if product > args.max_product:
        raise PlanInputError(
            f"the product has {grid.rows * grid.cols} cells x {dfa.num_states} DFA states = "
            f"{product} states, more than {args.max_product}",
            expected="a smaller map or task (raise the limit with --max-product)",
        )
    result = plan(TransitionSystem.from_grid(grid), dfa, start)
    path = [[int(r), int(c)] for r, c in result.path]
    if args.json:
        print_json({"satisfiable": result.satisfiable, "cost": result.cost, "path": path})
    elif result.satisfiable:
        print(f"satisfiable: {result.cost} moves")
        print("path: " + " ".join(f"{r},{c}" for r, c in path))
        print(draw(grid, result.path))
    else:
        print(f"unsatisfiable: no path from {start[0]},{start[1]} satisfies {formula!r}")
        print(draw(grid, [start]))
    return 0 if result.satisfiable else 1
