"""The one interface of a robot mind: built from (scenario, robot), initial state, pure step."""

from __future__ import annotations

from typing import Literal, Protocol, TypeVar

from tlswarm.core.scenario import Scenario
from tlswarm.wire.messages import Cmd, Obs, Share, Status

S = TypeVar("S")

MindKind = Literal["single", "team", "noisy", "dice", "synth"]
"""Which mind a robot runs; a log replay names it in its messages."""

StepResult = tuple[S, Cmd, Share, Status]
"""What one tick of a mind returns: its new state and the three messages it publishes."""


class Mind(Protocol[S]):
    """A robot's planner as the robot process, the harness and replay run it.

    A mind is an immutable value (a frozen dataclass) holding what the robot was given at
    launch; everything it learns lives in the state ``S``, which ``step`` returns anew. ``step``
    is pure: no I/O, no wall clock, no global random state; the same (state, obs, inbox) give
    the same outputs (the same encoded bytes) on any machine. Every Status it returns carries
    at most ``common.STATUS_PLAN_CELLS`` plan cells.

    ``transposable``: the state is a grid map with nothing else keyed on the grid's
    orientation, so ``logs.robot_replay``'s transposed planner (the same rules, other tie
    breaks) can run it on the transposed world.
    """

    @property
    def kind(self) -> MindKind:
        """Which mind this is (a class constant of each mind class)."""
        ...

    @property
    def transposable(self) -> bool:
        """Whether the transposed planner can run this mind (a class constant)."""
        ...

    @property
    def robot(self) -> int:
        """The robot id every message of this mind carries."""
        ...

    def initial(self) -> S:
        """The state before the first observation."""
        ...

    def step(self, state: S, obs: Obs, inbox: tuple[Share, ...]) -> StepResult[S]:
        """One tick: this tick's Obs and the neighbours' Shares of the previous tick in."""
        ...


M_co = TypeVar("M_co", covariant=True)


class MindClass(Protocol[M_co]):
    """What builds a mind: ``build(scenario, robot)`` (each mind class has it)."""

    def build(self, scenario: Scenario, robot: int) -> M_co:
        """The mind of robot ``robot`` of ``scenario`` (the scenario is checked already)."""
        ...


__all__ = ["Mind", "MindClass", "MindKind", "StepResult"]
