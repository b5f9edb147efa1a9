"""Scenario files with their logic checked: the formulas, the CSL task and the DICE layout."""

from __future__ import annotations

from pathlib import Path

from tlswarm.agents.logic.parser import FormulaError
from tlswarm.agents.logic.syntax import propositions
from tlswarm.agents.logic.translate import MAX_PROPOSITIONS, parse_memo
from tlswarm.core import scenario as _structure
from tlswarm.core.grid import Cell, Grid
from tlswarm.core.scenario import DoorDef, Scenario, ScenarioError, SemanticError, Synth, locate


class LogicSemantics:
    """The ``core.scenario.Semantics`` of the logic layer (formulas parsed once per text)."""

    def formula_propositions(self, text: str) -> tuple[str, ...]:
        try:
            found = propositions(parse_memo(text))
        except FormulaError as error:
            # One line: the formula's column and reason (the caret drawing is for the CLI).
            raise SemanticError(f"column {error.column}: {error.reason}") from None
        # The robot translating this task would refuse it at start-up (translate.to_dfa's
        # limit): refused here, before any process starts.
        if len(found) > MAX_PROPOSITIONS:
            raise SemanticError(
                f"the formula has {len(found)} propositions, more than a robot's task may have "
                f"(at most {MAX_PROPOSITIONS}: its DFA reads 2**{len(found)} letters)"
            )
        return found

    def check_csl(self, text: str) -> None:
        # Imported here: only a scenario with a CSL task needs the CSL parser, and every robot
        # process (and `replay --robot`) loads its scenario (~10 ms of start-up).
        from tlswarm.agents.logic.csl import CSLError, parse_csl

        try:
            parse_csl(text)
        except CSLError as error:
            at = "" if error.column is None else f" at column {error.column + 1}"
            raise SemanticError(f"{error.message}{at}") from None

    def check_dice_world(
        self,
        free: list[Cell],
        doors: dict[str, tuple[Cell, ...]],
        rates: dict[str, tuple[float, float]],
    ) -> None:
        # Imported here: the DICE layout pulls in the CTMDP model (scipy.sparse), which only a
        # scenario with a [dice] table needs; every robot process loads its scenario.
        from tlswarm.agents.ctmdp.dice_layout import check_world

        problem = check_world(free, doors, rates)
        if problem is not None:
            raise SemanticError(problem)

    def check_synth(
        self,
        task: str,
        synth: Synth,
        grid: Grid,
        start: Cell,
        doors: tuple[DoorDef, ...],
    ) -> None:
        """Refuse a [synth] task the robot could not play (unrealizable without an adversary,
        realizable with one) before any process starts."""
        # Imported here: the game solver is needed only by a scenario with a [synth] table.
        from tlswarm.agents.synth.runtime import check

        check(task, synth, grid, start, doors)


LOGIC = LogicSemantics()


def load_scenario(path: str | Path) -> Scenario:
    """Read and check a scenario file (``ScenarioError`` names file, line, key, expectation)."""
    return _check_models(_structure.load_scenario(path, LOGIC))


def parse_scenario(text: str, source: str = "<scenario>") -> Scenario:
    """Parse and check a scenario's TOML text."""
    return _check_models(_structure.parse_scenario(text, LOGIC, source=source))


def _check_models(scenario: Scenario) -> Scenario:
    """Refuse what a robot's model would get silently wrong, before any process starts.

    The chapter-5 (MOMDP) robot's motion model is one independent slip per tick: lasting slips
    (``slip_ticks`` > 1) and slow moves (``speed_noise`` > 0) are the DICE calibration's
    (docs/dice.md), and under noise its guarantee would describe another world.
    """
    if scenario.dice is not None or scenario.synth is not None:
        return scenario
    from tlswarm.agents.minds.select import noise_source

    noise = noise_source(scenario)
    if noise is None:
        return scenario
    motion = scenario.motion
    for key, off in (("slip_ticks", 1.0), ("speed_noise", 0.0)):
        if getattr(motion, key) != off:
            raise ScenarioError(
                f"{key} = {getattr(motion, key):g} with the noise at {noise}: the noisy "
                "robot's model knows only independent slips, one a tick (docs/momdp.md)",
                where=locate(scenario, "motion", key),
                expected=f"{key} = {off:g} in a noisy world, or a [dice] world",
            )
    return scenario
