"""Which mind a robot runs: DICE, synthesis, team, chapter-5 noisy or the single-robot mind."""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any, cast

from tlswarm.agents.minds.base import Mind, MindClass, MindKind
from tlswarm.agents.minds.steered import Steered
from tlswarm.core.scenario import Scenario, ScenarioError, locate

if TYPE_CHECKING:
    from tlswarm.agents.logic.traces import Distribution

# Where each mind class lives. A robot process imports only its own mind's module: the DICE
# mind pulls in the CTMDP solvers (scipy.sparse, scipy.optimize, sometimes scipy.stats), about
# a second of start-up and tens of MB per process that the other minds never use
# (tests/agents/test_robot_imports.py keeps it so).
_WHERE: dict[MindKind, tuple[str, str]] = {
    "single": ("tlswarm.agents.minds.single", "SingleMind"),
    "team": ("tlswarm.agents.minds.team", "TeamMind"),
    "noisy": ("tlswarm.agents.minds.noisy", "NoisyMind"),
    "dice": ("tlswarm.agents.minds.dice", "DiceMind"),
    "synth": ("tlswarm.agents.minds.synth", "SynthMind"),
}


def mind_class(kind: MindKind) -> MindClass[Mind[Any]]:
    """The mind class of ``kind``, its module imported on first use."""
    module, name = _WHERE[kind]
    return cast("MindClass[Mind[Any]]", getattr(importlib.import_module(module), name))


class _Minds(Mapping[MindKind, MindClass[Mind[Any]]]):
    """Every mind class by its kind; a class's module is imported when it is looked up."""

    def __getitem__(self, kind: MindKind) -> MindClass[Mind[Any]]:
        return mind_class(kind)

    def __iter__(self) -> Iterator[MindKind]:
        return iter(_WHERE)

    def __len__(self) -> int:
        return len(_WHERE)


MINDS: Mapping[MindKind, MindClass[Mind[Any]]] = _Minds()
"""Every mind class by its kind (each imported when looked up)."""


def kind_for(scenario: Scenario, robot: int) -> MindKind:
    """The kind of mind robot ``robot`` runs.

    A [dice] table makes every robot the DICE mind (it executes the policy synthesised for the
    CSL formula, docs/dice.md); a [synth] table the synthesis mind (it executes the Mealy
    strategy of its task against the world's inputs, docs/synth.md). A robot without its own
    task under a [task] formula is a team robot, except one robot alone with noise, which is
    the chapter-5 robot. Otherwise noisy sensing, slip or uncertain regions make the chapter-5
    (MOMDP) robot, and the rest run the single-robot mind of their own task.
    """
    if scenario.dice is not None:
        return "dice"
    if scenario.synth is not None:
        return "synth"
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
        refuse_noisy_team(scenario)
        from tlswarm.agents.minds.team import TeamMind

        return in_traffic(TeamMind.build(scenario, robot, distribution=distribution))
    return in_traffic(mind_class(kind).build(scenario, robot))


def in_traffic(mind: Mind[Any]) -> Mind[Any]:
    """``mind`` moving through the traffic rule (``minds.steered``), as every robot does."""
    return Steered(inner=mind, team=mind.kind == "team")


def noise_source(scenario: Scenario) -> str | None:
    """Where the scenario's noise is declared ("<file>:<line>: [table] key"), or None."""
    for region in scenario.uncertain:
        return locate(scenario, f"uncertain.{region.name}")
    confusion = scenario.sensing.confusion
    if confusion is not None and not confusion.exact:
        return (
            locate(scenario, "sensing", "confusion")
            if _inline(scenario)
            else locate(scenario, "sensing.confusion")
        )
    for key in ("false_positive", "false_negative"):
        if getattr(scenario.sensing, key):
            return locate(scenario, "sensing", key)
    if scenario.motion.slip:
        return locate(scenario, "motion", "slip")
    return None


def _inline(scenario: Scenario) -> bool:
    """Whether the confusion table is written inline (``confusion = {...}`` in [sensing])."""
    return "[sensing.confusion" not in scenario.text.replace(" ", "")


def refuse_noisy_team(scenario: Scenario) -> None:
    """Refuse team robots (chapter 4) under noisy sensing, slip or uncertain regions.

    The team mind plans on its projected local DFA with readings taken as exact; the MOMDP
    (chapter 5, ``minds.noisy``) is a one-robot plan whose belief does not take the partners'
    shared readings or their serving in. Rather than run such a team silently wrong, the
    scenario is refused, located at its noise (docs/momdp.md "Noise in teams").
    """
    team = [i for i in scenario.team() if kind_for(scenario, i) == "team"]
    where = noise_source(scenario) if team else None
    if where is None:
        return
    raise ScenarioError(
        f"robots {team} share the team task [task] formula and the scenario has noisy "
        "sensing, slip or uncertain regions; team robots (chapter 4) take readings and moves "
        "as exact and the MOMDP robot (chapter 5) plans alone, so the run would be silently "
        "wrong",
        where=where,
        expected="a team task without noise or [uncertain] tables, or robots with their own "
        "'task' (each then runs the MOMDP alone)",
    )


def noisy(scenario: Scenario) -> bool:
    """Whether the scenario has noisy sensing (bits or a confusion table that is not the
    identity), slip or uncertain regions (chapter 5)."""
    confusion = scenario.sensing.confusion
    return bool(
        scenario.uncertain
        or scenario.sensing.false_positive
        or scenario.sensing.false_negative
        or (confusion is not None and not confusion.exact)
        or scenario.motion.slip
    )
