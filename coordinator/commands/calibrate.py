"""`tlswarm calibrate SCENARIO.toml`: estimate a DICE scenario's CTMDP rates from pymunk runs."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from tlswarm.coordinator.commands._args import ArgumentError, positive_int, print_json

if TYPE_CHECKING:  # pymunk and scipy are imported when the command runs (fast --help)
    from tlswarm.sim.calibrate import Calibration, RateEstimate

# Runs far beyond these give intervals no narrower than the exponential model is accurate.
MAX_PRIMITIVES = 1_000_000
MAX_DOOR_MINUTES = 1e6


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "calibrate",
        help="estimate a DICE scenario's CTMDP rates from pymunk runs (MODEL.json, intervals)",
        description=(
            "Run the DICE scenario's motion primitives (go_X from every kind of region, as the "
            "DICE robot drives them, with the scenario's [motion] variability) and its doors "
            "in the pymunk world many times, and estimate the CTMDP's rates per minute: "
            "success and slip by region class, each door's opening and closing, by maximum "
            "likelihood (events / exposure) with exact 95% intervals. --out writes the "
            "calibrated CTMDP as MODEL.json (for `tlswarm csl`), --rates the estimates as "
            "JSON. Exit 0, 2 for bad input (not the DICE layout, bad values)."
        ),
    )
    p.add_argument("scenario", metavar="SCENARIO", help="a DICE scenario (examples/dice/dice.toml)")
    p.add_argument(
        "--primitives",
        type=positive_int,
        default=3000,
        metavar="N",
        help="motion primitives to run (default 3000)",
    )
    p.add_argument(
        "--door-minutes",
        type=float,
        default=2000.0,
        metavar="M",
        help="simulated minutes to watch the doors, over 4 seeds (default 2000)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the runs (default 0)")
    p.add_argument("--out", metavar="MODEL.json", help="write the calibrated CTMDP here")
    p.add_argument("--rates", metavar="RATES.json", help="write the estimates here")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=run)


def _line(name: str, e: RateEstimate) -> str:
    return (
        f"  {name:<34} {e.rate:9.4f}  [{e.lo:.4f}, {e.hi:.4f}]  "
        f"({e.events} events in {e.exposure:.1f} min)"
    )


def _human(c: Calibration, scenario: str) -> str:
    from tlswarm.sim.calibrate import KINDS

    lines = [
        f"calibration of {scenario}: {c.primitives} motion primitives, doors watched "
        f"{c.door_minutes:g} min",
        "rates per minute, maximum likelihood [exact 95% interval]:",
    ]
    lines += [_line(f"success, {k}", c.success[k]) for k in KINDS]
    lines += [
        _line(f"slip to another neighbour, {k}", c.slip[k]) for k in KINDS if c.slip[k].exposure > 0
    ]
    for name, (o, cl) in c.doors.items():
        lines += [_line(f"door {name} opens", o), _line(f"door {name} closes", cl)]
    return "\n".join(lines)


def _write(path: str, data: dict[str, Any], flag: str) -> None:
    try:
        Path(path).write_text(json.dumps(data, separators=(",", ":")) + "\n", encoding="utf-8")
    except OSError as error:
        raise ArgumentError(f"cannot write it ({error.strerror or error})", where=flag) from None


def run(args: argparse.Namespace) -> int:
    from tlswarm.agents.ctmdp import dice
    from tlswarm.agents.scenario import load_scenario
    from tlswarm.sim.calibrate import calibrate, calibrated_dice, check_dice

    if args.primitives > MAX_PRIMITIVES:
        raise ArgumentError(
            f"{args.primitives} primitives", where="--primitives", expected=f"<= {MAX_PRIMITIVES}"
        )
    if not (math.isfinite(args.door_minutes) and 0 < args.door_minutes <= MAX_DOOR_MINUTES):
        raise ArgumentError(
            f"{args.door_minutes:g} minutes",
            where="--door-minutes",
            expected=f"a time in (0, {MAX_DOOR_MINUTES:g}]",
        )
    if not 0 <= args.seed < 1 << 63:
        raise ArgumentError(f"{args.seed}", where="--seed", expected="an integer in [0, 2^63)")
    scenario = load_scenario(args.scenario)
    check_dice(scenario)
    result = calibrate(
        scenario, primitives=args.primitives, door_minutes=args.door_minutes, seed=args.seed
    )
    doors = tuple(d for d in dice.DOOR_NAMES if d in result.doors)
    data = result.to_json()
    data["door_rates"] = data.pop("doors")  # name -> rates; "doors" lists the model's bit order
    data |= {"scenario": args.scenario, "seed": args.seed, "doors": list(doors)}
    if args.out is not None:
        model = calibrated_dice(result, doors).to_json()
        model["description"] = (
            f"DICE calibrated from {args.scenario} (tlswarm calibrate, seed {args.seed}): "
            f"switching doors {', '.join(doors) or 'none'}; states as in examples/dice/dice.json"
        )
        _write(args.out, model, "--out")
    if args.rates is not None:
        _write(args.rates, data, "--rates")
    if args.json:
        print_json(data)
    else:
        print(_human(result, args.scenario))
        if args.out is not None:
            print(f"calibrated CTMDP written to {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The command alone (``python -m tlswarm.coordinator.commands.calibrate``), with the
    CLI's conventions: one line on stderr and exit 2 for bad input."""
    import sys

    from tlswarm.core.errors import TlswarmError
    from tlswarm.core.exits import BAD_INPUT, exit_code

    class _Parser(argparse.ArgumentParser):
        def error(self, message: str) -> NoReturn:
            self.exit(BAD_INPUT, f"{self.prog}: {message}\n")

    parser = _Parser(prog="tlswarm")
    register(parser.add_subparsers(dest="command", required=True, parser_class=_Parser))
    try:
        args = parser.parse_args(["calibrate", *(sys.argv[1:] if argv is None else argv)])
    except SystemExit as stop:  # argparse's own exit (bad argument, --help) as a status
        return int(stop.code or 0)
    try:
        return int(args.handler(args))
    except TlswarmError as error:
        print(f"tlswarm calibrate: {error}", file=sys.stderr)
        return exit_code(error)


if __name__ == "__main__":
    raise SystemExit(main())
