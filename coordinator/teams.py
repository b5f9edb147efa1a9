"""Team task distribution at launch: refuse a task the team cannot split, before any process."""

from __future__ import annotations

from tlswarm.agents.logic.traces import Distribution, TaskDistributionError
from tlswarm.agents.minds.select import refuse_noisy_team
from tlswarm.core.scenario import Scenario, ScenarioError


def check_team(scenario: Scenario) -> Distribution | None:
    """The team task distributed over the team robots' services, or None without a team.

    Raises ScenarioError (exit 2) naming the file and the [task] formula line when L(φ) is not
    trace-closed over the robots' alphabets, not a product language (both with the
    counterexample), or has no good prefix made of single events.
    """
    if not scenario.team():
        return None
    refuse_noisy_team(scenario)
    from tlswarm.agents.minds.team import team_distribution

    where = f"{scenario.source}:{_formula_line(scenario.text)}: [task] formula"
    try:
        distribution = team_distribution(scenario)
    except TaskDistributionError as error:
        raise ScenarioError(f"{where}: {error}") from None
    if not distribution.satisfiable:
        raise ScenarioError(
            f"{where}: no sequence of single served requests satisfies {scenario.team_task!r} "
            "(a team serves one request type per step, e.g. 'F (a & b)' is impossible)"
        )
    return distribution


def _formula_line(text: str) -> int:
    section = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line.startswith("["):
            section = line
        elif section == "[task]" and line.startswith("formula"):
            return number
    return 1


__all__ = ["check_team"]
