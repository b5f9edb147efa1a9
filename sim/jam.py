"""Jam detection: no robot has made progress for ``jam_ticks`` ticks (pure: no I/O, no clock).

Fed once per tick with the world state after the step and each commanding robot's done flag.
A tick makes *progress* when a request was served, the set of done robots changed, or the
*configuration* (every live robot's cell and every door's state) is not one of the last
``jam_ticks`` configurations (the start's included). After ``jam_ticks`` ticks in a row without
progress, while some live robot's Cmd said not done, the watch reports a ``Jam`` (those robots
and their cells) when nothing changed in the last ``jam_ticks`` of them: every robot stood
still. (Robots that move in a repeating pattern are not reported: robots shuttling between two
places, in neighbouring lanes, repeat their configurations and pass each other, and their
tasks progress where the sim cannot see it. The traffic rule makes robots that cannot get
past each other stand still, which is what this catches.) docs/sim.md "Jams".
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
    """A reported jam: the tick it was declared at, for how many ticks nobody had made progress
    (``jam_ticks`` unless robots shuttled on their own for a while first), and the live robots
    that were not done, with their cells, in id order."""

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
    hashes: tuple[int, ...] = ()  # their hashes: most ticks compare only these (64 robots)
    done: frozenset[int] = frozenset()  # robots whose last Cmd said done
    still: int = 0  # consecutive ticks without progress
    standing: int = 0  # of those, the last ticks in a row at which nothing changed

    def __post_init__(self) -> None:
        if self.jam_ticks < 0:
            raise ValueError(f"jam_ticks must be >= 0, got {self.jam_ticks}")

    @classmethod
    def start(cls, jam_ticks: int, state: WorldState) -> JamWatch:
        """The watch before tick 0, given the state ``World.reset`` returned."""
        history = (configuration(state),) if jam_ticks > 0 else ()
        return cls(jam_ticks=jam_ticks, history=history, hashes=tuple(map(hash, history)))

    def observe(self, state: WorldState, done: Mapping[int, bool]) -> tuple[JamWatch, Jam | None]:
        """Take the state after one step (its ``services`` are the step's) and the done flag
        of each robot that sent a Cmd for the step; a jam is reported on the tick the
        ``jam_ticks``-th tick without progress ends, or later when the robots then meet (and
        on every later tick while it lasts)."""
        if self.jam_ticks == 0:
            return self, None
        config = configuration(state)
        done_now = frozenset(i for i, flag in done.items() if flag)
        key = hash(config)
        seen = key in self.hashes and any(
            c == config for h, c in zip(self.hashes, self.history, strict=True) if h == key
        )
        progress = bool(state.services) or done_now != self.done or not seen
        keep = max(0, len(self.history) - self.jam_ticks + 1)
        history = (*self.history[keep:], config)
        hashes = (*self.hashes[keep:], key)
        if progress:
            return replace(
                self,
                history=history,
                hashes=hashes,
                done=done_now,
                still=0,
                standing=0,
            ), None
        watch = replace(
            self,
            history=history,
            hashes=hashes,
            done=done_now,
            still=self.still + 1,
            standing=self.standing + 1 if config == self.history[-1] else 0,
        )
        if watch.still < self.jam_ticks or watch.standing < self.jam_ticks:
            return watch, None
        failed = set(state.failed)
        waiting = tuple(
            (r.id, r.cell)
            for r in state.robots
            if r.id in done and not done[r.id] and r.id not in failed
        )
        if not waiting:
            return watch, None
        return watch, Jam(tick=state.tick, ticks=watch.still, robots=waiting)


def configuration(state: WorldState) -> Config:
    """Every live robot's cell (id order) and every door's state after a step."""
    robots = tuple((r.id, (int(r.cell[0]), int(r.cell[1]))) for r in state.robots if not r.failed)
    return (robots, tuple(state.doors))
