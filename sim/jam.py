"""Jam detection: no robot has made progress for ``jam_ticks`` ticks (pure: no I/O, no clock).

Fed once per tick with the world state after the step and each commanding robot's done flag.
A tick makes *progress* when a request was served, the set of done robots changed, or the
*configuration* (every live robot's cell and every door's state) is not one of the last
``jam_ticks`` configurations (the start's included). Standing still repeats the last one; a
livelock in which robots shuffle back and forth with a period of at most ``jam_ticks`` ticks
repeats one too, while a single robot walking back along its own path repeats the
configuration of 2j ticks before at step j, so it is never still for ``jam_ticks`` ticks.
After ``jam_ticks`` consecutive ticks without progress while some live robot's Cmd said not
done, the watch reports a ``Jam``: those robots and their cells. docs/sim.md "Jams".
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, replace

from tlswarm.core.grid import Cell
from tlswarm.sim.world import WorldState

Config = tuple[tuple[tuple[int, Cell], ...], tuple[bool, ...]]
"""(live robots' (id, cell) in id order, door states): what repeats when nobody gets on."""

_LEAD = re.compile(r"^no robot made progress for (\d+) ticks: ")
_ROBOT = re.compile(r"robot (\d+) at \[(-?\d+), (-?\d+)\]")


@dataclass(frozen=True, kw_only=True)
class Jam:
    """A reported jam: the tick it was declared at, how long nobody had made progress, and the
    live robots that were not done, with their cells, in id order."""

    tick: int
    ticks: int
    robots: tuple[tuple[int, Cell], ...]

    def detail(self) -> str:
        """The jammed event's text, e.g. ``no robot made progress for 100 ticks: robot 0 at
        [1, 8], robot 1 at [1, 9]`` (``parse_detail`` reads it back)."""
        where = ", ".join(f"robot {i} at [{c[0]}, {c[1]}]" for i, c in self.robots)
        return f"no robot made progress for {self.ticks} ticks: {where}"


def parse_detail(detail: str, tick: int) -> Jam | None:
    """The ``Jam`` a jammed event's detail (or an end reason ``jammed: <detail>``) describes;
    None when the text is not one."""
    text = detail.removeprefix("jammed: ")
    lead = _LEAD.match(text)
    if lead is None:
        return None
    robots = tuple(
        (int(m.group(1)), (int(m.group(2)), int(m.group(3))))
        for m in _ROBOT.finditer(text[lead.end() :])
    )
    return Jam(tick=tick, ticks=int(lead.group(1)), robots=robots)


@dataclass(frozen=True, kw_only=True)
class JamWatch:
    """The watch's state between ticks; ``observe`` returns the next one (0 turns it off)."""

    jam_ticks: int
    history: tuple[Config, ...] = ()  # the last jam_ticks configurations, oldest first
    done: frozenset[int] = frozenset()  # robots whose last Cmd said done
    still: int = 0  # consecutive ticks without progress

    def __post_init__(self) -> None:
        if self.jam_ticks < 0:
            raise ValueError(f"jam_ticks must be >= 0, got {self.jam_ticks}")

    @classmethod
    def start(cls, jam_ticks: int, state: WorldState) -> JamWatch:
        """The watch before tick 0, given the state ``World.reset`` returned."""
        history = (configuration(state),) if jam_ticks > 0 else ()
        return cls(jam_ticks=jam_ticks, history=history)

    def observe(self, state: WorldState, done: Mapping[int, bool]) -> tuple[JamWatch, Jam | None]:
        """Take the state after one step (its ``services`` are the step's) and the done flag
        of each robot that sent a Cmd for the step; a jam is reported on the tick the
        ``jam_ticks``-th tick without progress ends (and on every later one while it lasts)."""
        if self.jam_ticks == 0:
            return self, None
        config = configuration(state)
        done_now = frozenset(i for i, flag in done.items() if flag)
        progress = bool(state.services) or done_now != self.done or config not in self.history
        still = 0 if progress else self.still + 1
        keep = max(0, len(self.history) - self.jam_ticks + 1)
        history = (*self.history[keep:], config)
        watch = replace(self, history=history, done=done_now, still=still)
        if still < self.jam_ticks:
            return watch, None
        failed = set(state.failed)
        waiting = tuple(
            (r.id, r.cell)
            for r in state.robots
            if r.id in done and not done[r.id] and r.id not in failed
        )
        if not waiting:
            return watch, None
        return watch, Jam(tick=state.tick, ticks=self.jam_ticks, robots=waiting)


def configuration(state: WorldState) -> Config:
    """Every live robot's cell (id order) and every door's state after a step."""
    robots = tuple((r.id, (int(r.cell[0]), int(r.cell[1]))) for r in state.robots if not r.failed)
    return (robots, tuple(state.doors))
