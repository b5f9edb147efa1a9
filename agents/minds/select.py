"""Which mind a robot runs: DICE, team, chapter-5 noisy or the single-robot mind, by scenario."""

from __future__ import annotations

from typing import Any

from tlswarm.agents.logic.traces import Distribution
from tlswarm.agents.minds.base import Mind, MindClass, MindKind
from tlswarm.agents.minds.dice import DiceMind
from tlswarm.agents.minds.noisy import NoisyMind
from tlswarm.agents.minds.single import SingleMind
from tlswarm.agents.minds.steered import Steered
from tlswarm.agents.minds.team import TeamMind
from tlswarm.core.scenario import Scenario

MINDS: dict[MindKind, MindClass[Mind[Any]]] = {
    "single": SingleMind,
    "team": TeamMind,
    "noisy": NoisyMind,
    "dice": DiceMind,
}
"""Every mind class by its kind."""


def kind_for(scenario: Scenario, robot: int) -> MindKind:
    """The kind of mind robot ``robot`` runs.

    A [dice] table makes every robot the DICE mind (it executes the policy synthesised for the
    CSL formula, docs/dice.md). A robot without its own task under a [task] formula is a team
    robot, except one robot alone with noise, which is the chapter-5 robot. Otherwise noisy
    sensing, slip or uncertain regions make the chapter-5 (MOMDP) robot, and the rest run the
    single-robot mind of their own task.
    """
    if scenario.dice is not None:
        return "dice"
    alone = len(scenario.robots) == 1
    if (
        scenario.robots[robot].task is None
        and scenario.team_task is not None
        and not (alone and noisy(scenario))
    ):
        return "team"
    return "noisy" if noisy(scenario) else "single"


def mind_for(
    scenario: Scenario, robot: int, *, distribution: Distribution | None = None
) -> Mind[Any]:
    """The mind robot ``robot`` of ``scenario`` runs (``kind_for``), built, in traffic.

    ``distribution``: the team task's, when the caller computed it already (it is the same for
    every team robot of a scenario).
    """
    kind = kind_for(scenario, robot)
    if kind == "team":
        return in_traffic(TeamMind.build(scenario, robot, distribution=distribution))
    return in_traffic(MINDS[kind].build(scenario, robot))


def in_traffic(mind: Mind[Any]) -> Mind[Any]:
    """``mind`` moving through the traffic rule (``minds.steered``), as every robot does."""
    return Steered(inner=mind, team=mind.kind == "team")


def noisy(scenario: Scenario) -> bool:
    """Whether the scenario has noisy sensing, slip or uncertain regions (chapter 5)."""
    return bool(
        scenario.uncertain
        or scenario.sensing.false_positive
        or scenario.sensing.false_negative
        or scenario.motion.slip
    )
