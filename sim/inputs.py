"""The environment's inputs of a [synth] task, set by the world each tick: door states, seeded
request schedules, or the adversary playing the task's Moore counter-strategy."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from tlswarm.agents.synth.runtime import move_code, play_for
from tlswarm.core.grid import Cell
from tlswarm.core.scenario import Scenario, Synth
from tlswarm.sim.streams import sim_stream

# A schedule input j (index in the sorted inputs) draws from SeedSequence(seed, spawn_key=
# (SIM_STREAM, INPUTS_KEY, j)): far from robot ids and from the doors' key, so a run without
# [synth] schedules draws exactly what it drew before they existed.
INPUTS_KEY = 2_000_000_000


class Inputs:
    """The input letter of every tick (the names true, sorted), advanced with the world.

    ``first(doors)`` gives tick 0's; ``advance(before, after, doors)`` tick k+1's from the
    robot's cell before and after step k and the doors' state at k+1. Doors: the input is the
    door's open flag at the tick (its walls keep that state through the step). Schedules: a
    false input turns true with probability ``appear``, a true one false with ``disappear``,
    one uniform per schedule per step from its own stream. Adversary: Moore state ``m`` sets
    ``letter[m]``; the robot's move (read from its cell change) leads to ``next[m, move]``.
    Mutable, like the door chains: the world steps it once per tick.
    """

    def __init__(self, synth: Synth, seed: int, door_names: Sequence[str], scenario: Scenario):
        self.synth = synth
        self.names = synth.inputs
        self._door = {
            s.name: list(door_names).index(s.door) for s in synth.sources if s.door is not None
        }
        self._schedules = [
            (s.name, s.appear, s.disappear, sim_stream(seed, INPUTS_KEY, self.names.index(s.name)))
            for s in synth.sources
            if s.door is None
        ]
        self._value = {s.name: s.initial for s in synth.sources if s.door is None}
        self.counter = play_for(scenario).result.counter if synth.adversary else None
        self.moore = 0
        self.moves: list[int] = []  # the robot's answers the adversary read, step by step

    def _letter(self, doors: Sequence[bool]) -> tuple[str, ...]:
        if self.counter is not None:
            bits = int(self.counter.letter[self.moore])
            return tuple(p for j, p in enumerate(self.names) if bits >> j & 1)
        true = {name for name, k in self._door.items() if doors[k]}
        true |= {name for name, v in self._value.items() if v}
        return tuple(p for p in self.names if p in true)

    def first(self, doors: Sequence[bool]) -> tuple[str, ...]:
        return self._letter(doors)

    def advance(self, before: Cell, after: Cell, doors: Sequence[bool]) -> tuple[str, ...]:
        if self.counter is not None:
            code = move_code(before, after)
            nxt = int(self.counter.next[self.moore, code]) if code >= 0 else -1
            # -1: a move the counter-strategy never offered (not a unit step, into a wall):
            # cannot happen on the map; the machine then holds its state.
            self.moves.append(code)
            if nxt >= 0:
                self.moore = nxt
        for name, appear, disappear, rng in self._schedules:
            u = float(rng.random())
            self._value[name] = u >= disappear if self._value[name] else u < appear
        return self._letter(doors)


def schedule_draws(synth: Synth, seed: int, ticks: int) -> dict[str, np.ndarray]:
    """Every schedule input's values over ``ticks`` ticks, as the world draws them (for tests
    and the docs: the schedule is a function of the seed alone)."""
    out = {}
    for s in synth.sources:
        if s.door is not None:
            continue
        rng = sim_stream(seed, INPUTS_KEY, synth.inputs.index(s.name))
        value, seq = s.initial, [s.initial]
        for _ in range(ticks - 1):
            u = float(rng.random())
            value = u >= s.disappear if value else u < s.appear
            seq.append(value)
        out[s.name] = np.array(seq, dtype=bool)
    return out
