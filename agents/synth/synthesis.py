"""The synthesis entry point: spec, game, attractor, then a minimal Mealy or Moore machine."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.agents.synth import counter, mealy, small
from tlswarm.agents.synth.counter import Moore, Tc
from tlswarm.agents.synth.free import free_arena
from tlswarm.agents.synth.game import Arena, Solution, map_arena, solve
from tlswarm.agents.synth.mealy import Mealy
from tlswarm.agents.synth.spec import Spec


@dataclass(frozen=True, eq=False)
class Result:
    """A solved synthesis problem: the robot's minimal Mealy strategy when realizable, else the
    environment's minimal Moore counter-strategy and its transition system Tc."""

    spec: Spec
    arena: Arena
    solution: Solution
    mealy: Mealy | None
    counter: Moore | None
    tc: Tc | None

    @property
    def realizable(self) -> bool:
        return self.solution.realizable


def small_game(spec: Spec) -> bool:
    """Whether the free game of ``spec`` is solved end to end in plain Python (its local
    cells and robot nodes few enough that numpy's per-call cost would dominate)."""
    cells = sum(r.size for r in spec.tables.rows)
    return cells + spec.dfa.num_states * spec.num_inputs <= small.SMALL_PIPELINE


def game_of(
    spec: Spec, ts: TransitionSystem | None = None, start: Any = None
) -> tuple[Arena, Solution]:
    """The arena (free, or on ``ts`` from the state with key ``start``) and its solution."""
    arena = free_arena(spec) if ts is None else map_arena(spec, ts, ts.index(start))
    return arena, solve(arena)


def synthesize(
    formula: str,
    inputs: Iterable[str],
    *,
    outputs: Iterable[str] | None = None,
    ts: TransitionSystem | None = None,
    start: Any = None,
    minimal: bool = True,
) -> Result:
    """Solve the game of ``formula`` with environment ``inputs`` (every other proposition is the
    robot's), on the transition system ``ts`` from ``start`` when given; extract and (unless
    ``minimal`` is False) minimise the winner's strategy."""
    return solve_spec(Spec.of(formula, inputs, outputs), ts=ts, start=start, minimal=minimal)


def solve_spec(
    spec: Spec, *, ts: TransitionSystem | None = None, start: Any = None, minimal: bool = True
) -> Result:
    """``synthesize`` for a spec already built (its DFA translated)."""
    if ts is None and small_game(spec):
        arena, solution, m, c, tc = small.solve_free(spec, minimal)
        return Result(spec=spec, arena=arena, solution=solution, mealy=m, counter=c, tc=tc)
    arena, solution = game_of(spec, ts, start)
    if solution.realizable:
        m = mealy.extract(solution, spec.inputs, spec.outputs)
        return Result(
            spec=spec,
            arena=arena,
            solution=solution,
            mealy=m.minimize() if minimal else m,
            counter=None,
            tc=None,
        )
    c = counter.extract(solution, spec.inputs, spec.outputs)
    c = c.minimize() if minimal else c
    return Result(spec=spec, arena=arena, solution=solution, mealy=None, counter=c, tc=c.tc())
