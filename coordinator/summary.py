"""The run summary, computed from the MCAP log (never from the runner's memory)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tlswarm.logs.reader import RunLog
from tlswarm.sim.jam import Jam, parse_detail


@dataclass(frozen=True)
class RobotSummary:
    id: int
    outcome: str  # satisfied | unsatisfiable | undecided | failed
    ticks: int
    distance: float
    planning_p50_ms: float | None
    planning_p99_ms: float | None
    reason: str
    probability: float | None = None


@dataclass(frozen=True)
class RunSummary:
    outcome: str  # satisfied | unsatisfied | jammed | failed
    ticks: int
    log: str
    robots: tuple[RobotSummary, ...]
    warning: str | None
    jam: Jam | None = None  # the sim's jammed event: the robots that were not done, their cells

    def to_json(self) -> dict:
        return {
            "outcome": self.outcome,
            "jam": jam_json(self.jam),
            "ticks": self.ticks,
            "log": self.log,
            "robots": [
                {
                    "id": r.id,
                    "outcome": r.outcome,
                    "ticks": r.ticks,
                    "probability": r.probability,
                    "distance": round(r.distance, 6),
                    "planning_p50_ms": r.planning_p50_ms,
                    "planning_p99_ms": r.planning_p99_ms,
                    "reason": r.reason,
                }
                for r in self.robots
            ],
        }


def summarise(log: RunLog, *, failure: str | None = None) -> RunSummary:
    last_status: dict[int, dict[str, Any]] = {}
    decided: dict[int, int] = {}
    planning: dict[int, list[float]] = {}
    distance: dict[int, float] = {}
    last_pose: dict[int, tuple[float, float]] = {}
    failed: dict[int, str] = {}
    probability: dict[int, float] = {}
    jam: Jam | None = None
    for item in log.messages(decode="dict"):
        topic, data = item.topic, item.message
        if topic.endswith("/status"):
            robot = data["robot"]
            last_status[robot] = data
            planning.setdefault(robot, []).append(float(data.get("wall_planning_ms", 0.0)))
            if data.get("probability") is not None and robot not in probability:
                probability[robot] = float(data["probability"])
            if data["outcome"] != "running" and robot not in decided:
                decided[robot] = data["tick"]
        elif topic.endswith("/obs"):
            robot = data["robot"]
            x, y = data["pose"][0], data["pose"][1]
            if robot in last_pose:
                px, py = last_pose[robot]
                distance[robot] = distance.get(robot, 0.0) + math.hypot(x - px, y - py)
            last_pose[robot] = (x, y)
        elif (
            topic.endswith("/event")
            and data.get("kind") == "robot_failed"
            and data.get("robot") is not None
        ):
            failed[data["robot"]] = data.get("detail", "")
        elif topic.endswith("/event") and data.get("kind") == "jammed":
            jam = parse_detail(str(data.get("detail", "")), int(data.get("tick", 0)))
    robots = []
    for robot in log.robots:
        status = last_status.get(robot)
        times = planning.get(robot, [])
        if robot in failed:
            outcome, reason = "failed", failed[robot] or "declared failed"
        elif status is None:
            outcome, reason = "undecided", "no status recorded"
        elif status["outcome"] == "running":
            outcome, reason = "undecided", status.get("reason") or "still running at the end"
        else:
            outcome, reason = status["outcome"], status.get("reason", "")
        robots.append(
            RobotSummary(
                id=robot,
                outcome=outcome,
                # The tick its outcome was decided at, else the ticks it ran (README "Ticks").
                ticks=decided[robot] if robot in decided else _ran(status),
                distance=distance.get(robot, 0.0),
                planning_p50_ms=_pct(times, 50),
                planning_p99_ms=_pct(times, 99),
                reason=reason,
                probability=probability.get(robot),
            )
        )
    # The run's outcome; each robot's stays what it reported ("jammed" is the run's, not theirs).
    if failure is not None:
        overall = "failed"
    elif jam is not None:
        overall = "jammed"
    elif robots and all(r.outcome == "satisfied" for r in robots):
        overall = "satisfied"
    else:
        overall = "unsatisfied"
    return RunSummary(
        outcome=overall,
        ticks=log.ticks,
        log=str(log.path),
        robots=tuple(robots),
        warning=log.warning,
        jam=jam,
    )


def jam_json(jam: Jam | None) -> dict[str, Any] | None:
    """A jam as the summary's JSON has it: the tick, the ticks without progress, the robots."""
    if jam is None:
        return None
    return {
        "tick": jam.tick,
        "ticks": jam.ticks,
        "robots": [{"id": i, "cell": list(cell)} for i, cell in jam.robots],
    }


def _ran(status: dict[str, Any] | None) -> int:
    """Ticks a robot still running at the end ran: its last status's tick + 1."""
    return 0 if status is None else int(status.get("tick", 0)) + 1


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if values else None


def format_table(summary: RunSummary) -> str:
    head = (
        f"{'robot':>5}  {'outcome':<13} {'ticks':>6} {'distance':>9} "
        f"{'plan p50':>9} {'plan p99':>9}"
    )
    lines = [head, "-" * len(head)]
    for r in summary.robots:
        p50 = "-" if r.planning_p50_ms is None else f"{r.planning_p50_ms:.2f}ms"
        p99 = "-" if r.planning_p99_ms is None else f"{r.planning_p99_ms:.2f}ms"
        lines.append(
            f"{r.id:>5}  {r.outcome:<13} {r.ticks:>6} {r.distance:>8.1f}m {p50:>9} {p99:>9}"
        )
    if summary.jam is not None:
        lines.append(f"jammed at tick {summary.jam.tick}: {summary.jam.detail()}")
    lines.append(f"outcome: {summary.outcome} after {summary.ticks} ticks; log: {summary.log}")
    return "\n".join(lines)
