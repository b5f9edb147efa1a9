"""`tlswarm check RUN.mcap [FORMULA]`: the global monitor's verdict on a run's served requests."""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from tlswarm.coordinator.commands._args import add_log_limit
from tlswarm.core.errors import TlswarmError

if TYPE_CHECKING:  # the module imports mcap only when a command runs (fast start-up)
    from tlswarm.logs.reader import RunLog

# Orderings of same-tick events checked at most; beyond it the check is reported as skipped.
MAX_ORDERINGS = 5040


class CheckError(TlswarmError):
    """A log whose served-request records cannot be read, or no formula to check against."""


@dataclass(frozen=True)
class ServedRecord:
    tick: int
    event: str
    cell: tuple[int, int]
    robots: tuple[int, ...]

    def as_json(self) -> dict[str, Any]:
        return {
            "tick": self.tick,
            "event": self.event,
            "cell": list(self.cell),
            "robots": list(self.robots),
        }


def served_records(log: RunLog) -> list[ServedRecord]:
    """The log's served requests in tick order, one tick's by lowest serving robot id."""
    out = []
    for item in log.messages(decode="dict"):
        data = item.message
        if not item.topic.endswith("/event") or data.get("kind") != "served":
            continue
        try:
            detail = json.loads(data["detail"])
            record = ServedRecord(
                tick=int(data["tick"]),
                event=str(detail["event"]),
                cell=(int(detail["cell"][0]), int(detail["cell"][1])),
                robots=tuple(int(r) for r in detail["robots"]),
            )
        except (KeyError, TypeError, ValueError, IndexError) as error:
            raise CheckError(
                f"{log.path}: a served event at tick {data.get('tick')} has a malformed detail "
                f"{data.get('detail')!r} ({error}); expected JSON with event, cell, robots"
            ) from None
        out.append(record)
    return sorted(out, key=lambda r: (r.tick, min(r.robots), r.event))


def orderings(records: list[ServedRecord]) -> int:
    """How many words the same-tick reorderings give (product of factorials per tick)."""
    total = 1
    for _, group in itertools.groupby(records, key=lambda r: r.tick):
        total *= math.factorial(len(list(group)))
    return total


def reorderings(records: list[ServedRecord]) -> Iterator[tuple[str, ...]]:
    """Every word obtained by permuting the events of each tick (the tick order is kept)."""
    groups = [[r.event for r in g] for _, g in itertools.groupby(records, key=lambda r: r.tick)]
    for choice in itertools.product(*(itertools.permutations(g) for g in groups)):
        yield tuple(e for part in choice for e in part)


def check(log: RunLog, formula: str | None = None) -> dict[str, Any]:
    """The verdict of the merged trace, with the trace and the same-tick ordering check."""
    from tlswarm.agents.scenario import parse_scenario

    if formula is None:
        text = log.scenario
        team_task = (
            parse_scenario(text, source=f"{log.path} (scenario)").team_task if text else None
        )
        if team_task is None:
            raise CheckError(
                f"{log.path}: the run's scenario has no [task] formula; give FORMULA to check"
            )
        formula = team_task
    return check_records(served_records(log), formula)


def check_records(records: list[ServedRecord], formula: str) -> dict[str, Any]:
    """The monitor's verdict on records already in tick order (see ``check``)."""
    from tlswarm.agents.logic.monitor import Monitor
    from tlswarm.agents.logic.translate import build_dfa

    monitor = Monitor.of(build_dfa(formula))
    word = [(r.event,) for r in records]
    steps = monitor.trace(word)
    count = orderings(records)
    independent: bool | None = None
    if count <= MAX_ORDERINGS:
        verdicts = {monitor.verdict_of([(e,) for e in w]) for w in reorderings(records)}
        independent = len(verdicts) == 1
    return {
        "formula": formula,
        "verdict": steps[-1].verdict,
        "trace": [
            r.as_json() | {"verdict": s.verdict} for r, s in zip(records, steps[1:], strict=True)
        ],
        "orderings": count,
        "order_independent": independent,
    }


def run(args: argparse.Namespace) -> int:
    from tlswarm.coordinator.commands._args import (
        log_limit,
        print_json,
        read_formula,
    )
    from tlswarm.logs.reader import open_log

    formula = None if args.formula is None else read_formula(args.formula)
    log = open_log(args.log, warn=False, max_bytes=log_limit(args))
    if log.warning:
        print(f"tlswarm check: warning: {log.warning}", file=sys.stderr)
    result = check(log, formula)
    if args.json:
        print_json(result)
    else:
        print(f"formula: {result['formula']}")
        print(f"{'tick':>6}  {'event':<14} {'robots':<12} {'cell':<10} verdict")
        for row in result["trace"]:
            robots = ",".join(map(str, row["robots"]))
            cell = f"[{row['cell'][0]},{row['cell'][1]}]"
            print(f"{row['tick']:>6}  {row['event']:<14} {robots:<12} {cell:<10} {row['verdict']}")
        order = result["order_independent"]
        if order is None:
            note = f"not checked ({result['orderings']} orderings > {MAX_ORDERINGS})"
        else:
            note = (
                f"{'same' if order else 'DIFFERENT'} verdict over {result['orderings']} orderings"
            )
        print(f"same-tick reorderings: {note}")
        print(f"verdict: {result['verdict']} ({len(result['trace'])} served requests)")
    if result["order_independent"] is False:
        return 1
    return 0 if result["verdict"] == "good" else 1


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "check",
        help="global monitor verdict of a run's served requests (team runs)",
        description="Merge the requests served in RUN.mcap in tick order (events of one tick "
        "by lowest robot id) and run the LTL3 monitor of FORMULA (default: the run's [task] "
        "formula) over that word; also check that reordering events of the same tick does not "
        "change the verdict. Exit 0 when the verdict is good, 1 otherwise, 2 for bad input.",
    )
    p.add_argument("log", metavar="RUN.mcap", help="a tlswarm log")
    p.add_argument(
        "formula",
        metavar="FORMULA",
        nargs="?",
        help="scLTL formula to check (default: the run's [task]); @FILE reads it from FILE, "
        "@- from stdin",
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    add_log_limit(p)
    p.set_defaults(handler=run)
