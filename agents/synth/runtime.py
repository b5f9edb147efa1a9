"""A scenario's synthesis problem as the runtime plays it: the game on the robot's map, solved
once per process, with the moves it names and the checks a [synth] table gets at load."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.agents.synth import counter, mealy
from tlswarm.agents.synth.game import MOVE_NAMES, Arena, Gate, _gather, map_arena, solve
from tlswarm.agents.synth.spec import Spec
from tlswarm.agents.synth.synthesis import Result, solve_spec
from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import MOVES, Cell, Grid
from tlswarm.core.scenario import DoorDef, Scenario, ScenarioError, SemanticError, Synth, locate

Int64s = npt.NDArray[np.int64]

OFFSET_OF: dict[Cell, int] = {(0, 0): 0} | {
    offset: MOVE_NAMES.index(name) for name, offset in MOVES.items()
}
"""The move code (index in ``MOVE_NAMES``) of each cell offset."""


@dataclass(frozen=True, eq=False)
class Play:
    """The solved game of one robot's task on its map (the robot, the sim and a replay build
    the same one: the solution's ties are fixed).

    ``result`` holds the minimal Mealy strategy (realizable) or the environment's Moore
    counter-strategy and Tc; ``coop`` (unrealizable only) the fewest steps to acceptance per
    game node when the environment *helps*, which the robot follows since no strategy wins.
    """

    result: Result
    ts: TransitionSystem
    coop: Int64s | None

    @property
    def spec(self) -> Spec:
        return self.result.spec

    @property
    def arena(self) -> Arena:
        return self.result.arena

    def state(self, cell: Cell) -> int:
        return int(self.ts.index(cell))

    def node(self, cell: Cell, q: int) -> int:
        return self.state(cell) * int(self.spec.dfa.delta.shape[0]) + int(q)

    def positional(self, cell: Cell, q: int, letter: int) -> int | None:
        """The winning strategy's move code at game node (cell, q) on input ``letter``; None
        outside the robot's winning region (the positional strategy the Mealy machine was
        extracted from, for a robot knocked off its machine's path)."""
        node = self.node(cell, q)
        if self.result.solution.rank_env[node] < 0:
            return None
        edge = self.result.solution.robot_choice(np.array([node * self.arena.n_in + letter]))
        return int(self.arena.choice[int(edge[0])])

    def hopeful(self, cell: Cell, q: int, letter: int) -> int:
        """The move towards acceptance were the environment to help from here on (least
        ``coop`` rank, ties to the least code); "stay" when acceptance is out of reach."""
        coop = self.coop if self.coop is not None else cooperative(self.arena)
        a = self.arena
        robot_node = self.node(cell, q) * a.n_in + letter
        lo, hi = int(a.indptr[robot_node]), int(a.indptr[robot_node + 1])
        ranks = coop[a.target[lo:hi]]
        ok = np.flatnonzero(ranks >= 0)
        if not ok.size:
            return 0
        best = ok[ranks[ok] == ranks[ok].min()]
        return int(a.choice[lo:hi][best].min())


def cooperative(arena: Arena) -> Int64s:
    """Fewest rounds to a goal node when the environment and the robot both want it (-1: never),
    by backward breadth-first layers over every edge."""
    a = arena
    row_of_edge = np.repeat(np.arange(a.n_robot, dtype=np.int64), np.diff(a.indptr))
    order = np.argsort(a.target, kind="stable")
    rev_src = row_of_edge[order] // a.n_in  # the environment node before each edge
    rev_ptr = np.zeros(a.n_env + 1, dtype=np.int64)
    np.cumsum(np.bincount(a.target, minlength=a.n_env), out=rev_ptr[1:])
    rank = np.full(a.n_env, -1, dtype=np.int64)
    layer = np.flatnonzero(a.goal).astype(np.int64)
    rank[layer] = 0
    k = 0
    while layer.size:
        edges, _ = _gather(rev_ptr, layer)
        preds = np.unique(rev_src[edges])
        layer = preds[rank[preds] < 0]
        k += 1
        rank[layer] = k
    rank.setflags(write=False)
    return rank


_PLAYS: dict[tuple[object, ...], Play] = {}
_PLAYS_LIMIT = 64


def play_of(task: str, synth: Synth, grid: Grid, start: Cell, doors: tuple[DoorDef, ...]) -> Play:
    """The solved game of ``task`` with ``synth``'s inputs on ``grid`` from ``start``; a door
    input's door is a gate (entered only while open). Remembered per process."""
    key = (task, synth, grid.to_text(), tuple(sorted(grid.propositions())), start, doors)
    got = _PLAYS.get(key)
    if got is not None:
        return got
    spec = Spec.of(task, synth.inputs, synth.outputs)
    ts = TransitionSystem.from_grid(grid)
    by_name = {d.name: d for d in doors}
    gates = tuple(
        Gate(
            states=tuple(int(ts.index(c)) for c in by_name[s.door].cells),
            bit=spec.inputs.index(s.name),
        )
        for s in synth.sources
        if s.door is not None
    )
    if gates:
        arena = map_arena(spec, ts, ts.index(start), gates)
        result = _solved(spec, arena)
    else:
        result = solve_spec(spec, ts=ts, start=start)
    play = Play(result=result, ts=ts, coop=None if result.realizable else cooperative(result.arena))
    if len(_PLAYS) >= _PLAYS_LIMIT:
        _PLAYS.clear()
    _PLAYS[key] = play
    return play


def _solved(spec: Spec, arena: Arena) -> Result:
    """``solve_spec`` on an arena built here (with gates)."""
    solution = solve(arena)
    if solution.realizable:
        m = mealy.extract(solution, spec.inputs, spec.outputs).minimize()
        return Result(spec=spec, arena=arena, solution=solution, mealy=m, counter=None, tc=None)
    c = counter.extract(solution, spec.inputs, spec.outputs).minimize()
    return Result(spec=spec, arena=arena, solution=solution, mealy=None, counter=c, tc=c.tc())


def check(task: str, synth: Synth, grid: Grid, start: Cell, doors: tuple[DoorDef, ...]) -> None:
    """A [synth] table's game, decided (``SemanticError`` with the reason): realizable without
    an adversary (the world's inputs may do anything), unrealizable with one (it needs a
    counter-strategy to play)."""
    try:
        play = play_of(task, synth, grid, start, doors)
    except TlswarmError as error:
        raise SemanticError(error.what) from None
    result = play.result
    if not synth.adversary and not result.realizable:
        assert result.counter is not None
        raise SemanticError(
            f"the task {task!r} is unrealizable with inputs {list(synth.inputs)}: the "
            f"environment has a counter-strategy ({result.counter.num_states} states) that "
            "keeps the robot from ever satisfying it; set adversary = true to watch it play, "
            "or change the task"
        )
    if synth.adversary and result.realizable:
        assert result.mealy is not None
        raise SemanticError(
            f"adversary = true, but the task {task!r} is realizable: the robot wins against "
            f"every environment within {result.mealy.steps} steps, so there is no "
            "counter-strategy to play"
        )


def play_for(scenario: Scenario) -> Play:
    """The solved game of a [synth] scenario's (one) robot, checked as at load."""
    synth = scenario.synth
    if synth is None:
        raise ValueError("the scenario has no [synth] table")
    robot = scenario.robots[0]
    task = scenario.task_of(0)
    assert task is not None
    try:
        check(task, synth, scenario.grid, robot.start, scenario.doors)
    except SemanticError as error:
        raise ScenarioError(error.reason, where=locate(scenario, "synth")) from None
    return play_of(task, synth, scenario.grid, robot.start, scenario.doors)


def move_code(before: Cell, after: Cell) -> int:
    """The move code of a cell change (0 = stay); -1 for anything but a unit step."""
    return OFFSET_OF.get((after[0] - before[0], after[1] - before[1]), -1)


def moved(cell: Cell, code: int) -> Cell:
    """The cell a move code leads to from ``cell``."""
    if code == 0:
        return cell
    dr, dc = MOVES[MOVE_NAMES[code]]
    return (cell[0] + dr, cell[1] + dc)


__all__ = ["Play", "check", "cooperative", "move_code", "moved", "play_for", "play_of"]
