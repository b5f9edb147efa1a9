"""Team task distribution at launch: refuse a task the team cannot split, before any process."""

from __future__ import annotations

from tlswarm.agents.logic.traces import Distribution, TaskDistributionError
from tlswarm.agents.minds.select import refuse_noisy_team
from tlswarm.core.scenario import Scenario, ScenarioError, locate


def check_team(scenario: Scenario) -> Distribution | None:
    """The team task distributed over the team robots' services, or None without a team.

    Raises ScenarioError (exit 2) naming the file and the [task] formula line when L(φ) is not
    trace-closed over the robots' alphabets, not a product language (both with the
    counterexample), or has no good prefix made of single events.
    """
    check_sensing(scenario)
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


def check_sensing(scenario: Scenario) -> None:
    """Refuse a [sensing] confusion table the simulator would not draw from.

    ``sim.world.World.from_scenario`` builds its sensor from range and the two rates only
    (docs/momdp.md "Changes needed elsewhere"); until it passes the table on
    (``SensingSpec.of``), a run with one would sense exactly while the robots expect the
    table's errors. This check lets such runs through by itself once it does.
    """
    confusion = scenario.sensing.confusion
    if confusion is None or confusion.exact:
        return
    from tlswarm.sim.world import World

    if World.from_scenario(scenario).sensing.confusion != confusion:
        raise ScenarioError(
            "the simulator does not draw readings from [sensing] confusion yet "
            "(sim/world.py World.from_scenario drops it), so the run would sense exactly "
            "while the robots plan for the table's errors",
            where=locate(scenario, "sensing", "confusion")
            if "[sensing.confusion" not in scenario.text.replace(" ", "")
            else locate(scenario, "sensing.confusion"),
            expected="false_positive/false_negative instead, until the simulator takes the table",
        )


def _formula_line(text: str) -> int:
    section = None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if line.startswith("["):
            section = line
        elif section == "[task]" and line.startswith("formula"):
            return number
    return 1


__all__ = ["check_sensing", "check_team"]
