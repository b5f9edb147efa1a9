"""`tlswarm synth`: reactive synthesis of an scLTL task against environment inputs."""

from __future__ import annotations

import argparse

from tlswarm.coordinator.commands._args import add_formula, print_json, read_formula

# Map cells a game arena may have (README "Limits"): the game's positions are cells x DFA
# states x input letters, solved in Python.
MAX_SYNTH_CELLS = 10_000


def _names(text: str | None, flag: str) -> list[str] | None:
    if text is None:
        return None
    from tlswarm.agents.logic.syntax import NAME_PATTERN
    from tlswarm.agents.synth.spec import SynthInputError

    names = [n.strip() for n in text.split(",") if n.strip()]
    for n in names:
        if NAME_PATTERN.fullmatch(n) is None:
            raise SynthInputError(
                f"{n!r} is not a proposition name", where=flag, expected="NAME[,NAME...]"
            )
    return names


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "synth",
        help="reactive synthesis: a Mealy strategy for the robot, or the environment's "
        "counter-strategy",
        description=(
            "Solve the game of FORMULA in which the environment sets the --inputs each step and "
            "the robot answers with the other propositions (or, with --map, with a move whose "
            "entered cell's labels are its outputs). Prints the robot's minimal Mealy strategy "
            "when the task is realizable, else the environment's Moore counter-strategy and its "
            "transition system Tc. Exit 0 realizable, 1 unrealizable, 2 bad input."
        ),
    )
    add_formula(p, "F (r -> F g)")
    p.add_argument(
        "--inputs", default="", metavar="A,B", help="environment propositions (comma separated)"
    )
    p.add_argument(
        "--outputs",
        default=None,
        metavar="C,D",
        help="robot propositions; optional, checked: together with --inputs exactly the "
        "formula's propositions",
    )
    p.add_argument("--map", default=None, metavar="FILE", help="text map (as for tlswarm plan)")
    p.add_argument("--start", default=None, metavar="ROW,COL", help="start cell with --map")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="one JSON object on stdout")
    out.add_argument("--dot", action="store_true", help="Graphviz dot on stdout")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    # Imported here: every command module is loaded to register, only synth needs these.
    from tlswarm.agents.planning.transition_system import TransitionSystem
    from tlswarm.agents.synth.render import result_dot, result_json, result_text
    from tlswarm.agents.synth.spec import SynthInputError
    from tlswarm.agents.synth.synthesis import synthesize
    from tlswarm.coordinator.commands.plan import load_map, parse_start

    inputs = _names(args.inputs, "--inputs") or []
    outputs = _names(args.outputs, "--outputs")
    ts, start = None, None
    if (args.map is None) != (args.start is None):
        raise SynthInputError(
            "--map and --start go together", where="--map/--start", expected="both or neither"
        )
    if args.map is not None:
        grid = load_map(args.map, MAX_SYNTH_CELLS)
        if grid.rows * grid.cols > MAX_SYNTH_CELLS:
            raise SynthInputError(
                f"{grid.rows}x{grid.cols} = {grid.rows * grid.cols} cells",
                where=f"--map {args.map}",
                expected=f"a map of at most {MAX_SYNTH_CELLS} cells for a game (README Limits)",
            )
        start = parse_start(args.start, grid)
        ts = TransitionSystem.from_grid(grid)
    formula = read_formula(args.formula)
    result = synthesize(formula, inputs, outputs=outputs, ts=ts, start=start)
    if args.json:
        print_json(result_json(result, formula, start))
    elif args.dot:
        print(result_dot(result, formula))
    else:
        print(result_text(result, formula))
    return 0 if result.realizable else 1
