"""What every mind does the same way: moves, the cell of an obs, verdicts, merges, the plan cap."""

from __future__ import annotations

import operator
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from tlswarm.agents.planning.explore import Knowledge
from tlswarm.core.grid import MOVES, Cell
from tlswarm.core.scenario import Scenario
from tlswarm.wire.messages import Action, Obs, Outcome, Reading, Share, Verdict

# -- moves ------------------------------------------------------------------------------------

ACTION_OF: dict[Cell, Action] = {offset: cast(Action, move) for move, offset in MOVES.items()}
"""The motion primitive of each unit offset (row, col), the inverse of ``core.grid.MOVES``."""


def exact_robot_id(robot: int) -> int:
    """``robot`` as an exact int: minds build their messages unchecked from it (no bool)."""
    if isinstance(robot, bool):
        raise TypeError(f"robot id must be an integer, not {robot!r}")
    return int(operator.index(robot))


def action_towards(cell: Cell, nxt: Cell) -> Action:
    """The move from ``cell`` into the neighbouring ``nxt``; "stay" when it is not a neighbour."""
    return ACTION_OF.get((nxt[0] - cell[0], nxt[1] - cell[1]), "stay")


def action_along(path: Sequence[Cell]) -> Action:
    """The move that takes the first step of ``path`` ("stay" for a path of fewer than 2)."""
    return action_towards(path[0], path[1]) if len(path) > 1 else "stay"


def cell_of(obs: Obs) -> Cell:
    """The robot's cell as an exact int pair (messages are built unchecked from it)."""
    return (int(obs.cell[0]), int(obs.cell[1]))


# -- verdicts and outcomes --------------------------------------------------------------------

_OUTCOME_OF: dict[Verdict, Outcome] = {"good": "satisfied", "bad": "unsatisfiable"}
_VERDICT_OF: dict[Outcome, Verdict] = {"satisfied": "good", "unsatisfiable": "bad"}
REASON_OF: dict[Verdict, str] = {"good": "task satisfied", "bad": "the word so far is a bad prefix"}
"""The reason a mind gives for an outcome its monitor's verdict decided."""


def outcome_of(verdict: Verdict) -> Outcome | None:
    """The outcome a verdict decides: good -> satisfied, bad -> unsatisfiable, else None.

    A decided robot stays decided (its Cmd says done from then on): every mind applies this
    only while its outcome is "running".
    """
    return _OUTCOME_OF.get(verdict)


def verdict_of(outcome: Outcome) -> Verdict:
    """The verdict a decided outcome stands for ("inconclusive" while running)."""
    return _VERDICT_OF.get(outcome, "inconclusive")


def verdict_in(q: int, accepting: frozenset[int], rejecting: frozenset[int]) -> Verdict:
    """The LTL3 verdict of DFA state ``q``: good in an accepting state, bad in a rejecting one."""
    return "good" if q in accepting else "bad" if q in rejecting else "inconclusive"


# -- the plan cap -----------------------------------------------------------------------------

STATUS_PLAN_CELLS = 64
"""Status messages carry at most this many cells of the current plan: the full path can be
hundreds of cells, re-sent every tick by every robot."""


def capped(plan: Sequence[Cell]) -> tuple[Cell, ...]:
    """The first STATUS_PLAN_CELLS cells of ``plan``, as the tuple a Status carries."""
    if len(plan) > STATUS_PLAN_CELLS:
        return tuple(plan[:STATUS_PLAN_CELLS])
    return plan if type(plan) is tuple else tuple(plan)


# -- knowledge --------------------------------------------------------------------------------


def start_knowledge(scenario: Scenario, strip: frozenset[str] = frozenset()) -> Knowledge:
    """What a robot knows before sensing: the believed map on the scenario's known cells
    (nothing for known = "start"), without the labels in ``strip``."""
    belief, known = scenario.belief, scenario.known
    if belief is None or not known.any():
        return Knowledge.blank(scenario.grid.shape)
    if not strip:
        return Knowledge.from_grid(belief, known)
    labels = np.empty(belief.shape, dtype=object)
    for r in range(belief.rows):
        for c in range(belief.cols):
            labels[r, c] = frozenset(belief.labels[r, c] - strip)
    return Knowledge(known=known, free=belief.free, labels=labels)


@dataclass(frozen=True, eq=False)
class Merged:
    """Knowledge after a tick's news; whether any of it was news; the own readings that were.

    ``told`` are the own readings that said something the knowledge before the tick did not
    hold, in order: what a robot that shares only its news tells its neighbours.
    """

    knowledge: Knowledge
    learnt: bool
    told: tuple[Reading, ...]


def merge(
    knowledge: Knowledge,
    heard: Iterable[Share],
    own: Sequence[Reading],
    *,
    keep_known: bool = False,
    strip: frozenset[str] = frozenset(),
) -> Merged:
    """Heard shares' cells first, in robot-id order, then the own readings: what a robot
    senses itself this tick overrides what it was told (its own sensor is the freshest).

    ``keep_known``: only cells not known before are learnt (with their labels less ``strip``),
    for a robot whose map holds labels its sensor may misread.
    """
    if keep_known:
        return _learn_unknown(knowledge, heard, own, strip)
    before = knowledge
    learnt = False
    for share in sorted(heard, key=_robot_of):
        if share.cells and _news(knowledge, share.cells):
            knowledge = knowledge.update(share.cells)
            learnt = True
    told = _new_readings(before, own)
    # Against the knowledge before this tick the own news are exactly ``told``; only when a
    # share taught something first must they be checked again.
    if told if knowledge is before else _news(knowledge, own):
        knowledge = knowledge.update(own)
        learnt = True
    return Merged(knowledge=knowledge, learnt=learnt, told=told)


def _learn_unknown(
    knowledge: Knowledge, heard: Iterable[Share], own: Sequence[Reading], strip: frozenset[str]
) -> Merged:
    before = knowledge
    for readings in [*(s.cells for s in sorted(heard, key=_robot_of)), own]:
        new = [
            ((int(r.cell[0]), int(r.cell[1])), r.free, tuple(sorted(set(r.labels) - strip)))
            for r in readings
            if not knowledge.known[int(r.cell[0]), int(r.cell[1])]
        ]
        if new:
            knowledge = knowledge.update(new)
    known = before.known.item
    told = tuple(r for r in own if not known(r.cell))
    return Merged(knowledge=knowledge, learnt=knowledge is not before, told=told)


def _robot_of(share: Share) -> int:
    return share.robot


def _news(knowledge: Knowledge, readings: Iterable[Reading]) -> bool:
    """Whether any reading tells something the knowledge does not already hold."""
    return bool(_new_readings(knowledge, readings, first=True))


def _new_readings(
    knowledge: Knowledge, readings: Iterable[Reading], first: bool = False
) -> tuple[Reading, ...]:
    """The readings that tell something the knowledge does not hold, in order (only the
    first of them with ``first``)."""
    if not readings:
        return ()
    # ndarray.item returns a Python scalar: several times cheaper than indexing, per cell;
    # this runs on every reading of every tick.
    known, free, labels = knowledge.known.item, knowledge.free.item, knowledge.labels.item
    new = []
    for r in readings:
        c = r.cell
        if not known(c) or free(c) != r.free:
            new.append(r)
        elif r.free and (r.labels or labels(c)) and labels(c) != frozenset(r.labels):
            # (no labels read where the cell has none: frozenset(()) is the empty set)
            new.append(r)
        else:
            continue
        if first:
            break
    return tuple(new) if new else ()
