"""`tlswarm info RUN.mcap`: channels, message counts, ticks, robots and outcome of a log."""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from tlswarm.coordinator.commands._args import add_log_limit, log_limit, print_json

if TYPE_CHECKING:  # mcap is imported when the command runs (fast --help)
    from tlswarm.logs.reader import RunLog


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "info",
        help="summarise a run log: channels, message counts, ticks, robots, outcome",
        description=(
            "Read a tlswarm MCAP log (also one cut short by a crash, with a warning) and print "
            "its channels with message counts, the ticks it covers, its robots and the outcome."
        ),
    )
    p.add_argument("log", metavar="RUN.mcap", help="a log written by tlswarm run")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_log_limit(p)
    p.set_defaults(handler=run)


def describe(log: RunLog) -> dict[str, Any]:
    """The facts `info` prints, as one JSON-ready object."""
    robots: dict[int, dict[str, Any]] = {}

    def entry(robot: int) -> dict[str, Any]:
        return robots.setdefault(
            robot, {"id": robot, "outcome": "undecided", "ticks": 0, "messages": 0}
        )

    for r in log.robots:
        entry(r)
    end: dict[str, Any] | None = None
    jam: dict[str, Any] | None = None
    failures: list[dict[str, Any]] = []
    for topic in log.topics("status"):
        if _statuses_at_once(log, topic, entry):
            continue
        # Decoded to dataclasses: a payload that does not fit its type is a LogError, not a crash.
        for item in log.messages(topic):
            status = item.message
            robot = entry(status.robot)
            # A robot's ticks: the tick its outcome was decided at, else the ticks it ran
            # (coordinator/summary.py's definition, README "Ticks").
            if robot["outcome"] in ("undecided", "running"):
                robot["ticks"] = item.tick + 1 if status.outcome == "running" else item.tick
            robot["outcome"] = status.outcome
            robot["dfa_state"] = status.dfa_state
            robot["verdict"] = status.verdict
    for item in log.messages(log.topics("event")):
        event = item.message
        if event.kind == "end":
            end = {"tick": item.tick, "detail": event.detail}
        elif event.kind == "jammed":
            # Imported here: sim.jam brings the world (numpy, pymunk), which only a jam needs.
            from tlswarm.sim.jam import parse_detail

            found = parse_detail(event.detail, item.tick)
            robots_at = [] if found is None else found.robots
            jam = {
                "tick": item.tick,
                "detail": event.detail,
                "robots": [{"id": i, "cell": list(cell)} for i, cell in robots_at],
            }
        elif event.robot is not None and "fail" in event.kind:
            failures.append({"tick": item.tick, "robot": event.robot, "detail": event.detail})
            entry(event.robot)["outcome"] = "failed"
    for info in log.channels.values():
        if info.robot is not None and info.robot in robots:
            robots[info.robot]["messages"] += info.count
    outcomes = [r["outcome"] for r in robots.values()]
    # "jammed" is how the run ended (the sim's jammed event); each robot keeps its own outcome.
    if jam is not None:
        overall = "jammed"
    elif not robots:
        overall = "unknown"
    elif all(o == "satisfied" for o in outcomes):
        overall = "satisfied"
    elif any(o == "failed" for o in outcomes):
        overall = "failed"
    elif all(o in ("satisfied", "unsatisfiable") for o in outcomes):
        overall = "unsatisfied"
    else:
        overall = "undecided"
    return {
        "log": str(log.path),
        "run_id": log.run_id,
        "name": log.metadata.get("name", ""),
        "seed": log.seed,
        "format_version": log.format_version,
        "complete": log.complete,
        "warning": log.warning,
        "ticks": log.ticks,
        "messages": log.message_count,
        "channels": [
            {"topic": c.topic, "schema": c.schema, "count": c.count, "pids": list(c.pids)}
            for c in log.channels.values()
        ],
        "robots": [robots[r] for r in sorted(robots)],
        "failures": failures,
        "end": end,
        "jam": jam,
        "outcome": overall,
    }


# A Status payload is the codec's canonical JSON (sorted keys, no spaces): a key is `"name":`,
# and no string value can hold that sequence (its quotes are escaped), so these find the
# top-level fields and only them.
_OUTCOME = re.compile(rb'"outcome":"([a-z]+)"')
_ROBOT = re.compile(rb'"robot":([0-9]+)[,}]')
_OUTCOMES = ("running", "satisfied", "unsatisfiable", "failed")  # wire.messages.Outcome


def _statuses_at_once(log: RunLog, topic: str, entry: Callable[[int], dict[str, Any]]) -> bool:
    """The loop of ``describe`` over one robot's statuses, reading each one's outcome from its
    bytes and decoding only the last (whose DFA state and verdict are printed): what `info`
    spends on a long log's statuses. False, with nothing changed, when a payload is not of the
    codec's shape; the caller then decodes every status."""
    from tlswarm.wire.messages import Status, WireError, type_for_schema

    info = log.channels.get(topic)
    rows = log.rows_of(topic)
    if info is None or info.robot is None or not rows:
        return False
    try:
        if type_for_schema(info.schema) is not Status:
            return False
    except WireError:
        return False
    own = str(info.robot).encode()
    outcomes = []
    for row in rows:
        data = row[4]
        outcome, robot = _OUTCOME.search(data), _ROBOT.search(data)
        if outcome is None or robot is None or robot.group(1) != own:
            return False
        text = outcome.group(1).decode()
        if text not in _OUTCOMES:
            return False
        outcomes.append(text)
    last = log.decode(rows[-1])  # the strict decode (a LogError if it does not fit)
    if last.robot != info.robot or last.outcome != outcomes[-1]:
        return False
    robot_entry = entry(info.robot)
    for row, outcome_text in zip(rows, outcomes, strict=True):
        # The same rule as the loop in ``describe``.
        if robot_entry["outcome"] in ("undecided", "running"):
            robot_entry["ticks"] = row[0] + 1 if outcome_text == "running" else row[0]
        robot_entry["outcome"] = outcome_text
    robot_entry["dfa_state"] = last.dfa_state
    robot_entry["verdict"] = last.verdict
    return True


def _described(topic: str) -> bool:
    """The topics ``describe`` decodes: the robots' statuses and the run's events."""
    return topic.endswith(("/status", "/event"))


def run(args: argparse.Namespace) -> int:
    from tlswarm.logs.reader import open_log

    # Only the statuses and events are read into memory: every channel's count, the ticks and
    # the number of messages still come from the whole file.
    log = open_log(args.log, warn=False, topics=_described, max_bytes=log_limit(args))
    facts = describe(log)
    if log.warning:
        print(f"tlswarm info: warning: {log.warning}", file=sys.stderr)
    if args.json:
        print_json(facts)
        return 0
    print(_text(facts))
    return 0


def _text(facts: dict[str, Any]) -> str:
    lines = [
        f"log       {facts['log']}",
        f"run       {facts['run_id']}  name {facts['name'] or '-'}  seed {facts['seed']}",
        f"state     {'complete' if facts['complete'] else 'CUT SHORT (recorder did not finish)'}",
        f"ticks     {facts['ticks']}   messages {facts['messages']}",
        f"outcome   {facts['outcome']}"
        + (f"  (run ended at tick {facts['end']['tick']})" if facts["end"] else ""),
    ]
    if facts["jam"]:
        lines.append(f"jammed    at tick {facts['jam']['tick']}: {facts['jam']['detail']}")
    lines.append("")
    width = max([len("topic"), *(len(c["topic"]) for c in facts["channels"])])
    lines.append(f"{'topic':<{width}}  {'schema':<16} {'count':>7}")
    for c in facts["channels"]:
        lines.append(f"{c['topic']:<{width}}  {c['schema']:<16} {c['count']:>7}")
    if facts["robots"]:
        lines += ["", f"{'robot':>5}  {'outcome':<14} {'ticks':>6} {'messages':>9}"]
        for r in facts["robots"]:
            lines.append(f"{r['id']:>5}  {r['outcome']:<14} {r['ticks']:>6} {r['messages']:>9}")
    for f in facts["failures"]:
        lines.append(f"robot {f['robot']} failed at tick {f['tick']}: {f['detail']}")

    return "\n".join(lines)
