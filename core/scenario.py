"""Scenario files (DESIGN.md §6): TOML parsed into a validated, immutable Scenario value.

The structure is checked here; what needs the logic (formulas, CSL, the DICE layout) is asked of
a ``Semantics`` that the caller passes in (``tlswarm.agents.scenario`` holds the real one), so
this bottom layer imports nothing of the layers above and the errors stay located.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, NoReturn, Protocol

import numpy as np
import numpy.typing as npt

from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import Cell, Grid, MapError


class ScenarioError(TlswarmError):
    """A scenario file is wrong: the message names the file, line, key and what was expected."""


class SemanticError(Exception):
    """Raised by a ``Semantics`` check: ``reason`` is the part of the message after the key."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Semantics(Protocol):
    """The checks of a scenario that need the logic layer; each raises ``SemanticError``."""

    def formula_propositions(self, text: str) -> tuple[str, ...]:
        """The propositions of an scLTL formula (``text`` parsed once per text)."""
        ...

    def check_csl(self, text: str) -> None:
        """A CSL formula parses."""
        ...

    def check_dice_world(
        self,
        free: list[Cell],
        doors: dict[str, tuple[Cell, ...]],
        rates: dict[str, tuple[float, float]],
    ) -> None:
        """The map and doors are the DICE layout."""
        ...


class SynthSemantics(Semantics, Protocol):
    """A ``Semantics`` that can also decide a ``[synth]`` table's game (issue 18): a
    ``Semantics`` without ``check_synth`` gets the structural checks only, and the robot and
    the simulator refuse an unrealizable task at start-up instead."""

    def check_synth(
        self, task: str, synth: Synth, grid: Grid, start: Cell, doors: tuple[DoorDef, ...]
    ) -> None:
        """Solve the game: realizable without an adversary, unrealizable with one."""
        ...


NONE_CLASS = "none"  # the observation class of a cell that holds no region (Fig. 5.1)
CONFUSION_TOLERANCE = 1e-9  # how far a confusion row's sum may be from one


@dataclass(frozen=True, eq=True)
class Confusion:
    """Observation classes with sensing errors between them (Fig. 5.1, issue 16 part 3).

    ``classes`` are region names (sorted) then ``"none"`` (a cell with no region of the table);
    ``matrix[t][o]`` = P(the sensor reports class ``o`` | the cell's true class is ``t``), each
    row summing to one. A cell emits one class: the one label of its own among ``classes``, or
    ``"none"``; labels outside the table are read exactly.
    """

    classes: tuple[str, ...]
    matrix: tuple[tuple[float, ...], ...]

    def __init__(self, *, classes: tuple[str, ...] | list[str], matrix: Any) -> None:
        names = tuple(str(c) for c in classes)
        rows = tuple(tuple(float(x) for x in row) for row in matrix)
        if not names or names[-1] != NONE_CLASS or len(set(names)) != len(names):
            raise TlswarmError(
                f"confusion classes {list(names)}",
                expected=f'distinct class names ending with "{NONE_CLASS}"',
            )
        if len(rows) != len(names) or any(len(row) != len(names) for row in rows):
            raise TlswarmError(
                f"confusion matrix of {len(rows)} rows for {len(names)} classes",
                expected="a square matrix, one row and one column per class",
            )
        for name, row in zip(names, rows, strict=True):
            if any(not (0.0 <= x <= 1.0) for x in row) or abs(sum(row) - 1) > CONFUSION_TOLERANCE:
                raise TlswarmError(
                    f"confusion row {name!r} = {list(row)}",
                    expected=f"probabilities summing to 1 (within {CONFUSION_TOLERANCE})",
                )
        object.__setattr__(self, "classes", names)
        object.__setattr__(self, "matrix", rows)

    @staticmethod
    def two_class(label: str, false_positive: float, false_negative: float) -> Confusion:
        """Today's per-label bits for one label as a table: the two-class special case."""
        fp, fn = float(false_positive), float(false_negative)
        return Confusion(classes=(label, NONE_CLASS), matrix=((1 - fn, fn), (fp, 1 - fp)))

    @property
    def exact(self) -> bool:
        """Whether every class is always reported as itself."""
        return all(
            x == (1.0 if t == o else 0.0)
            for t, row in enumerate(self.matrix)
            for o, x in enumerate(row)
        )

    def index(self, name: str) -> int:
        return self.classes.index(name)

    def p(self, true: str, observed: str) -> float:
        """P(reported ``observed`` | true class ``true``)."""
        return self.matrix[self.index(true)][self.index(observed)]

    def class_of(self, labels: frozenset[str] | set[str] | tuple[str, ...]) -> str:
        """The class a cell with these labels emits (its one label among the classes, or
        "none"); the scenario refuses maps where a cell would hold two."""
        mine = [c for c in self.classes[:-1] if c in labels]
        if len(mine) > 1:
            raise TlswarmError(
                f"a cell labelled {sorted(labels)} holds the classes {mine}",
                expected="at most one class of the confusion table per cell",
            )
        return mine[0] if mine else NONE_CLASS

    def draw_order(self, true: str) -> tuple[tuple[int, ...], tuple[float, ...]]:
        """Class indices in the order a uniform picks them, and the cumulative probabilities:
        the errors first (table order), the true class last. For the two-class table this is
        exactly today's draw (reported iff u < fp when absent, u >= fn when present)."""
        t = self.index(true)
        order = (*tuple(o for o in range(len(self.classes)) if o != t), t)
        total, cum = 0.0, []
        for o in order:
            total += self.matrix[t][o]
            cum.append(total)
        return order, tuple(cum)


@dataclass(frozen=True)
class Sensing:
    range: int = 2
    false_positive: float = 0.0
    false_negative: float = 0.0
    # Observation classes with their confusion table (issue 16 part 3); None: the per-label
    # false-positive/false-negative bits above (the two-class case, per label).
    confusion: Confusion | None = None


@dataclass(frozen=True)
class Motion:
    """Actuator variability (docs/dice.md "Calibration"), drawn from each robot's motion stream.

    ``slip``: per-tick probability that a slip begins (the move is lost); ``slip_ticks``: a
    slip goes on into the next tick with probability 1 - 1/slip_ticks (1: every tick draws
    afresh, the original semantics); ``speed_noise``: the standard deviation of the per-tick
    speed factor min(1, max(0, 1 + speed_noise * z)), z standard normal (0: off).
    """

    slip: float = 0.0
    slip_ticks: float = 1.0
    speed_noise: float = 0.0


@dataclass(frozen=True)
class Uncertain:
    """A region of interest whose place is uncertain (chapter 5): candidate cells and a prior."""

    name: str
    candidates: tuple[Cell, ...]
    prior: tuple[float, ...]


@dataclass(frozen=True)
class DoorDef:
    """A door (sim/doors.py): the cells it guards, its rates per minute, its initial state."""

    name: str
    cells: tuple[Cell, ...]
    open_rate: float
    close_rate: float
    open: bool = True


@dataclass(frozen=True)
class Dice:
    """A DICE run (docs/dice.md): the robot executes the policy synthesised for ``formula``."""

    formula: str
    epsilon: float = 1e-4


@dataclass(frozen=True)
class InputSource:
    """Where the world sets one input proposition of a ``[synth]`` task (docs/synth.md):
    ``door`` (true while that door is open), or a seeded request schedule (a false input
    becomes true with probability ``appear`` per tick, a true one false with ``disappear``)."""

    name: str
    door: str | None = None
    appear: float = 0.0
    disappear: float = 0.0
    initial: bool = False

    @property
    def kind(self) -> Literal["door", "schedule"]:
        return "door" if self.door is not None else "schedule"


@dataclass(frozen=True)
class Synth:
    """A ``[synth]`` table: the robot's task has environment inputs (issue 18, part 3).

    ``inputs`` (sorted) are the task's propositions the world sets; the robot's are the rest
    (``outputs``, when the file lists them, checked as a partition). Either every input has a
    ``source`` (input order), or ``adversary``: the simulator plays the environment's
    counter-strategy of the (unrealizable) task for all of them.
    """

    inputs: tuple[str, ...]
    sources: tuple[InputSource, ...] = ()
    adversary: bool = False
    outputs: tuple[str, ...] | None = None


@dataclass(frozen=True)
class RobotSpec:
    id: int
    start: Cell
    task: str | None
    services: tuple[str, ...]
    comm_range: float


@dataclass(frozen=True, eq=False)
class Scenario:
    """One run's configuration. ``known`` is the mask of cells the robots know before sensing;
    ``belief`` the map they believe there (equal to ``grid`` unless a prior map says otherwise).
    """

    name: str
    seed: int
    max_ticks: int
    control_period: float
    deadline: float
    grid: Grid
    belief: Grid
    known: npt.NDArray[np.bool_]
    known_mode: str
    cell_size: float
    labels: dict[str, str]
    sensing: Sensing
    motion: Motion
    team_task: str | None
    threshold: float | None
    uncertain: tuple[Uncertain, ...]
    robots: tuple[RobotSpec, ...]
    text: str
    source: str
    doors: tuple[DoorDef, ...] = ()
    dice: Dice | None = None
    # End the run "jammed" when no robot made progress for this many ticks (sim/jam.py);
    # 0 turns the check off.
    jam_ticks: int = 100
    # What a noisy robot's guarantee covers (issue 16): "run" (the run's remaining moves, the
    # default), "unbounded" (eventually), or a number of moves.
    horizon: int | Literal["run", "unbounded"] = "run"
    # Environment inputs of the robot's task (issue 18, docs/synth.md); None: no [synth].
    synth: Synth | None = None

    def with_overrides(self, *, seed: int | None = None, max_ticks: int | None = None) -> Scenario:
        return replace(
            self,
            seed=self.seed if seed is None else int(seed),
            max_ticks=self.max_ticks if max_ticks is None else int(max_ticks),
        )

    def propositions(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.labels.values()) | set(self.grid.propositions())))

    def task_of(self, robot: int) -> str | None:
        spec = self.robots[robot]
        if spec.task is None and self.dice is not None:
            return self.dice.formula  # a DICE robot's task is the CSL specification
        return spec.task if spec.task is not None else self.team_task

    def team(self) -> tuple[int, ...]:
        """The robots that share the team task: those with no own task (none without [task])."""
        if self.team_task is None:
            return ()
        return tuple(r.id for r in self.robots if r.task is None)

    def owners(self) -> dict[str, tuple[int, ...]]:
        """Request type -> the team robots that serve it (all of them must serve it jointly)."""
        out: dict[str, list[int]] = {}
        for i in self.team():
            for event in self.robots[i].services:
                out.setdefault(event, []).append(i)
        return {event: tuple(ids) for event, ids in sorted(out.items())}


# Allowed keys per table: name -> (types, required). Types are Python types accepted by TOML.
_NUM = (int, float)
_SCHEMA: dict[str, dict[str, tuple[tuple[type, ...], bool]]] = {
    "run": {
        "name": ((str,), False),
        "seed": ((int,), False),
        "max_ticks": ((int,), False),
        "jam_ticks": ((int,), False),
        "control_period": (_NUM, False),
        "deadline": (_NUM, False),
    },
    "world": {
        "map": ((str,), True),
        "known": ((str,), False),
        "cell_size": (_NUM, False),
    },
    "labels": {},
    "sensing": {
        "range": ((int,), False),
        "false_positive": (_NUM, False),
        "false_negative": (_NUM, False),
        "confusion": ((dict,), False),
    },
    "motion": {"slip": (_NUM, False), "slip_ticks": (_NUM, False), "speed_noise": (_NUM, False)},
    "task": {
        "formula": ((str,), False),
        "threshold": (_NUM, False),
        "horizon": ((str, int), False),
    },
    "robot": {
        "start": ((list,), True),
        "task": ((str,), False),
        "services": ((list,), False),
        "comm_range": (_NUM, False),
    },
    "door": {
        "cells": ((list,), True),
        "open_rate": (_NUM, True),
        "close_rate": (_NUM, True),
        "open": ((bool,), False),
    },
    "dice": {"formula": ((str,), True), "epsilon": (_NUM, False)},
    "synth": {
        "inputs": ((list,), True),
        "outputs": ((list,), False),
        "adversary": ((bool,), False),
        "source": ((dict,), False),
    },
    "source": {
        "door": ((str,), False),
        "appear": (_NUM, False),
        "disappear": (_NUM, False),
        "initial": ((bool,), False),
    },
}
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class _Locator:
    """Finds the line of a key in the TOML text, for messages (tomllib keeps no positions)."""

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()

    def line_of(self, table: str, key: str | None = None, index: int | None = None) -> int:
        current, count, table_line = None, -1, 0
        for number, raw in enumerate(self.lines, start=1):
            line = raw.strip()
            header = re.match(r"^\[\[?\s*([A-Za-z0-9_.\"-]+)\s*\]\]?", line)
            if header:
                current = header.group(1)
                if current == table:
                    count += 1
                    if index is None or count == index:
                        table_line = number
                continue
            in_table = current == table and (index is None or count == index)
            if in_table and key is not None and re.match(rf"^{re.escape(key)}\s*=", line):
                return number
        return table_line or 1


def locate(scenario: Scenario, table: str, key: str | None = None) -> str:
    """``"<file>:<line>: [table] key"``: where a key of the scenario's text is, for the
    messages of checks made after loading (team selection, launch)."""
    line = _Locator(scenario.text).line_of(table, key)
    return f"{scenario.source}:{line}: [{table}]" + (f" {key}" if key else "")


#: A scenario file larger than this is refused before it is read (README "Limits"): the
#: largest map the runtime takes (MAX_MAP_CELLS) and a known map of the same size fit, and
#: tomllib reads it in seconds (~1 MB/s of numbers on the loaded 2-core box).
MAX_SCENARIO_BYTES = 4 << 20
#: Map cells (rows x columns) a scenario may have; larger maps are refused before parsing.
MAX_MAP_CELLS = 1 << 20
#: Seeds are numpy SeedSequence entropy as one signed 64-bit value, as `run --seed` checks.
MAX_SEED = (1 << 63) - 1


def load_scenario(path: str | Path, semantics: Semantics) -> Scenario:
    path = Path(path)
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except OSError as error:
        raise ScenarioError(f"{path}: cannot read the scenario ({error.strerror})") from None
    if size > MAX_SCENARIO_BYTES:
        raise ScenarioError(
            f"{path}: the file has {size} bytes",
            expected=f"a scenario of at most {MAX_SCENARIO_BYTES >> 20} MB",
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ScenarioError(f"{path}: cannot read the scenario ({error})") from None
    return parse_scenario(text, semantics, source=str(path))


def parse_scenario(text: str, semantics: Semantics, source: str = "<scenario>") -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{source}: not valid TOML: {error}") from None
    except RecursionError:
        # tomllib parses nested arrays and inline tables recursively
        raise ScenarioError(
            f"{source}: not valid TOML: arrays or inline tables nested too deeply",
            expected="a scenario (no value nests more than a few levels)",
        ) from None
    try:
        return _Builder(text, source, semantics).build(data)
    except RecursionError:  # a nested value reached a check that walks it
        raise ScenarioError(
            f"{source}: a value is nested too deeply", expected="a scenario"
        ) from None


class _Builder:
    def __init__(self, text: str, source: str, semantics: Semantics) -> None:
        self.text = text
        self.source = source
        self.where = _Locator(text)
        self.semantics = semantics

    def fail(
        self,
        table: str,
        key: str | None,
        message: str,
        index: int | None = None,
        *,
        expected: str | None = None,
    ) -> NoReturn:
        line = self.where.line_of(table, key, index)
        name = table if index is None else f"{table}[{index}]"
        item = f"[{name}]" + (f" {key}" if key else "")
        raise ScenarioError(message, where=f"{self.source}:{line}: {item}", expected=expected)

    def table(self, data: dict[str, Any], name: str) -> dict[str, Any]:
        value = data.get(name, {})
        if not isinstance(value, dict):
            self.fail(name, None, "expected a table")
        self.check_keys(name, value)
        return value

    def check_keys(
        self, name: str, value: dict[str, Any], index: int | None = None, table: str | None = None
    ) -> None:
        schema = _SCHEMA[name]
        if name == "labels":
            return
        where = table or name
        for key, item in value.items():
            if key not in schema:
                self.fail(where, key, f"unknown key; expected one of {sorted(schema)}", index)
            types, _ = schema[key]
            # bool is an int subclass in Python; TOML true/false is never a number here.
            if (isinstance(item, bool) and bool not in types) or not isinstance(item, types):
                expected = " or ".join(t.__name__ for t in types)
                self.fail(where, key, f"expected {expected}, got {type(item).__name__}", index)
        for key, (_, required) in schema.items():
            if required and key not in value:
                self.fail(where, None, f"missing required key {key!r}", index)

    def number(
        self, table: str, key: str, value: float, lo: float, hi: float, index: int | None = None
    ) -> float:
        if not lo <= value <= hi or math.isnan(value):
            self.fail(table, key, f"expected a number in [{lo}, {hi}], got {value}", index)
        return float(value)

    def motion(self, table: dict[str, Any]) -> Motion:
        """[motion]: slip in [0, 1], slip_ticks in [1, 1e6] ticks, speed_noise in [0, 10]."""
        return Motion(
            slip=self.number("motion", "slip", table.get("slip", 0.0), 0.0, 1.0),
            slip_ticks=self.number("motion", "slip_ticks", table.get("slip_ticks", 1.0), 1.0, 1e6),
            speed_noise=self.number(
                "motion", "speed_noise", table.get("speed_noise", 0.0), 0.0, 10.0
            ),
        )

    def build(self, data: dict[str, Any]) -> Scenario:
        """The whole file; the checks run in a fixed order, so a file's first error is stable."""
        self.top_tables(data)
        run = self.table(data, "run")
        if "world" not in data:
            self.fail("world", None, "missing")
        world = self.table(data, "world")
        labels = self.labels(self.table(data, "labels"))
        sensing_t = self.table(data, "sensing")
        motion_t = self.table(data, "motion")
        task_t = self.table(data, "task")
        name, seed, max_ticks, jam_ticks, control_period, deadline = self.run(run)
        grid, known_mode, known, belief, cell_size = self.world(world, labels)
        sensing = self.sensing(sensing_t, grid)
        motion = self.motion(motion_t)
        team_task, threshold = self.task(task_t)
        horizon = self.horizon(task_t)
        dice = self.dice(data["dice"]) if "dice" in data else None
        request_types = set(grid.propositions()) | set(labels.values())
        if team_task is not None:
            request_types |= set(self.formula_props(team_task))
        robots = self.robots(data.get("robot"), request_types, grid, team_task, dice is not None)
        if team_task is not None:
            self.team_services(robots, request_types, labels)
        uncertain = self.uncertain(data.get("uncertain", {}), grid)
        if "confusion" in sensing_t:
            confusion = self.confusion(sensing_t, grid, labels, uncertain)
            sensing = replace(sensing, confusion=confusion)
        doors = self.doors(data.get("doors", {}), grid)
        if dice is not None:
            self.dice_world(grid, doors)
        synth = None
        if "synth" in data:
            synth = self.synth(data["synth"], robots, team_task, grid, labels, doors, known_mode)
        return Scenario(
            name=name,
            seed=seed,
            max_ticks=max_ticks,
            control_period=control_period,
            deadline=deadline,
            grid=grid,
            belief=belief,
            known=known,
            known_mode=known_mode,
            cell_size=cell_size,
            labels=labels,
            sensing=sensing,
            motion=motion,
            team_task=team_task,
            threshold=threshold,
            uncertain=uncertain,
            robots=robots,
            text=self.text,
            source=self.source,
            doors=doors,
            dice=dice,
            jam_ticks=jam_ticks,
            horizon=horizon,
            synth=synth,
        )

    def top_tables(self, data: dict[str, Any]) -> None:
        known_tables = (set(_SCHEMA) - {"door", "source"}) | {"uncertain", "doors"}
        for key in data:
            if key not in known_tables:
                line = self.where.line_of(key)
                raise ScenarioError(
                    f"{self.source}:{line}: unknown table [{key}]; expected one of "
                    f"{sorted(known_tables)}"
                )

    def run(self, run: dict[str, Any]) -> tuple[str, int, int, int, float, float]:
        """``[run]``: name, seed, max_ticks, jam_ticks, control_period, deadline."""
        name = run.get("name", Path(self.source).stem if self.source != "<scenario>" else "run")
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            self.fail("run", "name", "expected letters, digits, '_', '-' or '.' (a file name part)")
        seed = run.get("seed", 0)
        if not 0 <= seed <= MAX_SEED:
            self.fail("run", "seed", f"expected an integer in [0, 2^63), got {seed}")
        max_ticks = run.get("max_ticks", 1000)
        if max_ticks < 1:
            self.fail("run", "max_ticks", f"expected a positive integer, got {max_ticks}")
        jam_ticks = run.get("jam_ticks", 100)
        if jam_ticks < 0:
            self.fail(
                "run",
                "jam_ticks",
                f"expected an integer >= 0 (0 turns the jam check off), got {jam_ticks}",
            )
        control_period = self.number(
            "run", "control_period", run.get("control_period", 0.5), 1e-3, 60
        )
        deadline = self.number("run", "deadline", run.get("deadline", 10.0), 0.01, 3600)
        return name, seed, max_ticks, jam_ticks, control_period, deadline

    def world(
        self, world: dict[str, Any], labels: dict[str, str]
    ) -> tuple[Grid, str, npt.NDArray[np.bool_], Grid, float]:
        """``[world]``: the grid, the known mode, its mask, the believed map and the cell size."""
        map_line = self.where.line_of("world", "map")
        lines = world["map"].strip("\n").split("\n")
        cells = len(lines) * max(map(len, lines))
        if cells > MAX_MAP_CELLS:
            self.fail(
                "world",
                "map",
                f"{len(lines)} rows x {max(map(len, lines))} columns = {cells} cells",
                expected=f"at most {MAX_MAP_CELLS} cells",
            )
        try:
            grid = Grid.parse(world["map"], labels or None, first_line=map_line + 1)
        except MapError as error:
            raise ScenarioError(f"{self.source}: [world] map: {error}") from None
        known_mode, known, belief = self.known(world.get("known", "start"), grid, labels)
        cell_size = self.number("world", "cell_size", world.get("cell_size", 1.0), 1e-3, 1e3)
        return grid, known_mode, known, belief, cell_size

    def sensing(self, table: dict[str, Any], grid: Grid) -> Sensing:
        sensed = table.get("range", 2)
        if sensed > grid.rows + grid.cols:
            # Past rows + cols cells (more than any distance on the map), a wider range sees
            # nothing more: clamped, so a range of 10^6 costs what the map's size costs.
            sensed = grid.rows + grid.cols
        sensing = Sensing(
            range=sensed,
            false_positive=self.number(
                "sensing", "false_positive", table.get("false_positive", 0.0), 0.0, 1.0
            ),
            false_negative=self.number(
                "sensing", "false_negative", table.get("false_negative", 0.0), 0.0, 1.0
            ),
        )
        if sensing.range < 1:
            # A robot must at least see its 4-neighbours, or exploration could never move it.
            self.fail("sensing", "range", f"expected an integer >= 1, got {sensing.range}")
        return sensing

    def confusion(
        self,
        table: dict[str, Any],
        grid: Grid,
        labels: dict[str, str],
        uncertain: tuple[Uncertain, ...],
    ) -> Confusion:
        """``[sensing.confusion]``: rows = true class, columns = observed class, each a table
        of probabilities; classes are regions (map labels or [uncertain.NAME]) and "none"."""
        rows_t = table["confusion"]
        if "false_positive" in table or "false_negative" in table:
            self.fail(
                "sensing",
                "confusion",
                "false_positive/false_negative given beside a confusion table",
                expected="either the two rates or a confusion table, not both",
            )
        regions = set(grid.propositions()) | {u.name for u in uncertain}
        declared = regions | set(labels.values())
        if NONE_CLASS in declared:
            self.fail(
                "labels",
                None,
                f'a region is named "{NONE_CLASS}", the class of cells without a region',
                expected="another name for the region",
            )
        known = [*sorted(declared), NONE_CLASS]

        def check_name(name: str, row: str, col: str | None) -> None:
            if name == NONE_CLASS or name in regions:
                return
            if name in declared:
                self.confusion_fail(
                    row,
                    col,
                    f"class {name!r} has no region: no cell of the map carries it and no "
                    f"[uncertain.{name}] places it",
                    expected="a class that some cell of the map or an [uncertain] table holds",
                )
            self.confusion_fail(row, col, f"unknown class {name!r}", expected=f"one of {known}")

        for row, entries in rows_t.items():
            check_name(row, row, None)
            if not isinstance(entries, dict):
                self.confusion_fail(
                    row, None, "a row that is no table", expected="{observed class = probability}"
                )
            for col in entries:
                check_name(col, row, col)
        if NONE_CLASS not in rows_t:
            self.fail(
                "sensing.confusion",
                None,
                f'missing row "{NONE_CLASS}" (the cells without a region)',
                expected="a row per class",
            )
        classes = (*tuple(sorted(set(rows_t) - {NONE_CLASS})), NONE_CLASS)
        matrix = []
        for row in classes:
            entries = rows_t[row]
            for col, value in entries.items():
                if col not in rows_t:
                    self.confusion_fail(
                        row, col, f"observed class {col!r} has no row", expected="a row per class"
                    )
                ok = isinstance(value, int | float) and not isinstance(value, bool)
                if not ok or not math.isfinite(value) or not 0.0 <= value <= 1.0:
                    sign = "is negative" if ok and value < 0 else "is not a probability"
                    self.confusion_fail(
                        row, col, f"entry {value!r} {sign}", expected="a probability in [0, 1]"
                    )
            total = math.fsum(float(v) for v in entries.values())
            if abs(total - 1.0) > CONFUSION_TOLERANCE:
                self.confusion_fail(
                    row,
                    None,
                    f"row {row!r} sums to {total!r}",
                    expected=f"probabilities summing to 1 (within {CONFUSION_TOLERANCE})",
                )
            matrix.append(tuple(float(entries.get(col, 0.0)) for col in classes))
        self.one_class_per_cell(classes, grid, uncertain)
        return Confusion(classes=classes, matrix=tuple(matrix))

    def one_class_per_cell(
        self, classes: tuple[str, ...], grid: Grid, uncertain: tuple[Uncertain, ...]
    ) -> None:
        """Each cell emits one class (Fig. 5.1): no cell with two, and every uncertain region
        a class whose candidates hold no other class, whichever placement is true."""
        names = set(classes)
        for r, c in np.argwhere(grid.free).tolist():
            mine = sorted(names & grid.labels_at((r, c)))
            if len(mine) > 1:
                self.fail(
                    "sensing.confusion",
                    None,
                    f"cell {[r, c]} holds the classes {mine}",
                    expected="one class per cell",
                )
        seen: dict[Cell, str] = {}
        for region in uncertain:
            where = f"uncertain.{region.name}"
            if region.name not in names:
                self.fail(
                    where,
                    None,
                    "an uncertain region that is no class of the [sensing] confusion table",
                    expected=f"a row {region.name!r} in [sensing.confusion]",
                )
            for cell in region.candidates:
                other = sorted((names & grid.labels_at(cell)) - {region.name})
                if cell in seen or other:
                    holder = seen.get(cell) or other[0]
                    self.fail(
                        where,
                        "candidates",
                        f"candidate {list(cell)} may hold class {holder!r} too",
                        expected="one class per cell, whichever placement is true",
                    )
                seen[cell] = region.name

    def confusion_fail(self, row: str, col: str | None, message: str, *, expected: str) -> NoReturn:
        """Located at the row's own sub-table when it has one, else at the row's line."""
        sub = f"sensing.confusion.{row}"
        if re.search(rf"^\s*\[\s*{re.escape(sub)}\s*\]", self.text, re.MULTILINE):
            self.fail(sub, col, message, expected=expected)
        line = self.where.line_of("sensing.confusion", row)
        item = row if col is None else f"{row}.{col}"
        raise ScenarioError(
            message, where=f"{self.source}:{line}: [sensing.confusion] {item}", expected=expected
        )

    def task(self, table: dict[str, Any]) -> tuple[str | None, float | None]:
        """``[task]``: the team formula and the threshold, each optional."""
        team_task: str | None = table.get("formula")
        if team_task is not None:
            self.formula("task", "formula", team_task)
        threshold: float | None = table.get("threshold")
        if threshold is not None:
            threshold = self.number("task", "threshold", threshold, 0.0, 1.0)
        return team_task, threshold

    def horizon(self, table: dict[str, Any]) -> int | Literal["run", "unbounded"]:
        """``[task] horizon``: "run" (default), "unbounded", or a number of moves >= 0."""
        value = table.get("horizon", "run")
        if value == "run":
            return "run"
        if value == "unbounded":
            return "unbounded"
        if isinstance(value, int) and not isinstance(value, bool) and value >= 0:
            return value
        self.fail(
            "task", "horizon", f'expected "run", "unbounded" or an integer >= 0, got {value!r}'
        )

    def dice_world(self, grid: Grid, doors: tuple[DoorDef, ...]) -> None:
        """A DICE run's map and doors must be the DICE layout (asked of the semantics)."""
        free = [(int(r), int(c)) for r, c in np.argwhere(grid.free).tolist()]
        cells = {d.name: d.cells for d in doors}
        rates = {d.name: (d.open_rate, d.close_rate) for d in doors}
        try:
            self.semantics.check_dice_world(free, cells, rates)
        except SemanticError as error:
            self.fail("dice", None, error.reason)

    def labels(self, table: dict[str, Any]) -> dict[str, str]:
        out: dict[str, str] = {}
        for letter, name in table.items():
            if len(letter) != 1 or not letter.isalpha():
                self.fail("labels", letter, "expected a single map letter as the key")
            if not isinstance(name, str) or not _IDENT.match(name):
                self.fail(
                    "labels", letter, f"expected a proposition name (identifier), got {name!r}"
                )
            out[letter] = name
        return out

    def known(
        self, value: str, grid: Grid, labels: dict[str, str]
    ) -> tuple[str, npt.NDArray[np.bool_], Grid]:
        rows, cols = grid.shape
        if value == "all":
            return "all", np.ones((rows, cols), dtype=bool), grid
        if value == "start":
            return "start", np.zeros((rows, cols), dtype=bool), grid
        if "\n" not in value.strip():
            self.fail("world", "known", f"expected 'all', 'start' or a map with '?', got {value!r}")
        lines = [line for line in value.splitlines() if line.strip()]
        mask = np.zeros((rows, cols), dtype=bool)
        belief_lines = []
        for r in range(rows):
            line = lines[r] if r < len(lines) else ""
            if len(lines) != rows or len(line.rstrip()) > cols:
                self.fail("world", "known", f"expected a map of the same size ({rows}x{cols})")
            chars = []
            for c in range(cols):
                ch = line[c] if c < len(line) else "#"
                mask[r, c] = ch != "?"
                chars.append(grid.letters[r, c] if ch == "?" else ch)
            belief_lines.append("".join(chars))
        try:
            belief = Grid.parse("\n".join(belief_lines), labels or None)
        except MapError as error:
            self.fail("world", "known", str(error))
        return "map", mask, belief

    def formula(self, table: str, key: str, text: str, index: int | None = None) -> None:
        try:
            self.semantics.formula_propositions(text)
        except SemanticError as error:
            self.fail(table, key, f"bad formula {text!r}: {error.reason}", index)

    def formula_props(self, text: str) -> tuple[str, ...]:
        return self.semantics.formula_propositions(text)  # checked by formula() before

    def team_services(
        self, robots: tuple[RobotSpec, ...], request_types: set[str], labels: dict[str, str]
    ) -> None:
        """Every request type needs a team robot that serves it (chapter 4 teams)."""
        team = [r for r in robots if r.task is None]
        for r in team:
            if not r.services:
                self.fail("robot", "services", "a team robot needs at least one service", r.id)
        served = {e for r in team for e in r.services}
        for event in sorted(request_types - served):
            letters = [k for k, v in labels.items() if v == event]
            offer = ", ".join(f"robot {r.id}: {list(r.services)}" for r in team)
            message = (
                f"request type {event!r} is served by no team robot ({offer}); expected it in "
                "some [[robot]] services"
            )
            if letters:
                self.fail("labels", letters[0], message)
            self.fail("task", "formula", message)

    def robots(
        self, value: Any, props: set[str], grid: Grid, team_task: str | None, dice: bool = False
    ) -> tuple[RobotSpec, ...]:
        if value is None:
            self.fail("robot", None, "missing: expected at least one [[robot]] table")
        if not isinstance(value, list):
            self.fail("robot", None, "expected an array of tables [[robot]]")
        specs = []
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                self.fail(
                    "robot",
                    None,
                    f"expected a table, got {type(item).__name__}",
                    i,
                    expected="[[robot]] tables (start = [row, col], task = ...)",
                )
            self.check_keys("robot", item, i)
            start = item["start"]
            if len(start) != 2 or not all(
                isinstance(x, int) and not isinstance(x, bool) for x in start
            ):
                self.fail("robot", "start", f"expected [row, column] integers, got {start}", i)
            cell = (start[0], start[1])
            if not grid.in_bounds(cell):
                self.fail(
                    "robot",
                    "start",
                    f"cell {list(cell)} is outside the {grid.rows}x{grid.cols} map",
                    i,
                )
            if not grid.is_free(cell):
                self.fail("robot", "start", f"cell {list(cell)} is a wall; expected a free cell", i)
            task = item.get("task")
            if task is not None:
                self.formula("robot", "task", task, i)
            elif team_task is None and not dice:
                self.fail(
                    "robot", None, "no task: give this robot a 'task' or set [task] formula", i
                )
            services = item.get("services")
            if services is None:
                services = sorted(props)
            for s in services:
                if not isinstance(s, str) or s not in props:
                    self.fail(
                        "robot",
                        "services",
                        f"unknown proposition {s!r}; expected one of {sorted(props)}",
                        i,
                    )
            if len(set(services)) != len(services):
                self.fail("robot", "services", f"{services} names a request type twice", i)
            comm = item.get("comm_range", math.inf)
            if comm < 0:
                self.fail("robot", "comm_range", f"expected a non-negative number, got {comm}", i)
            specs.append(
                RobotSpec(
                    id=i, start=cell, task=task, services=tuple(services), comm_range=float(comm)
                )
            )
        starts = [s.start for s in specs]
        for i, s in enumerate(starts):
            if starts.index(s) != i:
                self.fail(
                    "robot", "start", f"cell {list(s)} is also robot {starts.index(s)}'s start", i
                )
        return tuple(specs)

    def uncertain(self, value: Any, grid: Grid) -> tuple[Uncertain, ...]:
        if not isinstance(value, dict):
            self.fail("uncertain", None, "expected tables [uncertain.NAME]")
        out = []
        for name, table in value.items():
            where = f"uncertain.{name}"
            if not isinstance(table, dict):
                self.fail(where, None, "expected a table with 'candidates' and 'prior'")
            unknown = set(table) - {"candidates", "prior"}
            if unknown:
                self.fail(where, sorted(unknown)[0], "unknown key; expected 'candidates', 'prior'")
            cands = table.get("candidates")
            if not isinstance(cands, list) or not cands:
                self.fail(where, "candidates", "expected a non-empty list of [row, column]")
            cells = []
            for cand in cands:
                if not (_is_cell(cand) and grid.is_free((cand[0], cand[1]))):
                    self.fail(where, "candidates", f"{cand} is not a free cell of the map")
                cells.append((int(cand[0]), int(cand[1])))
            prior = table.get("prior", [1.0 / len(cells)] * len(cells))
            numbers = isinstance(prior, list) and all(
                isinstance(p, int | float) and not isinstance(p, bool) and math.isfinite(p)
                for p in prior
            )
            if (
                not numbers
                or len(prior) != len(cells)
                or abs(sum(prior) - 1.0) > 1e-9
                or min(prior) < 0
            ):
                self.fail(where, "prior", "expected one probability per candidate, summing to 1")
            out.append(
                Uncertain(name=name, candidates=tuple(cells), prior=tuple(map(float, prior)))
            )
        return tuple(out)

    def doors(self, value: Any, grid: Grid) -> tuple[DoorDef, ...]:
        """``[doors.NAME]`` tables: a door's cells (free, 4-connected, not another door's),
        its rates per minute (> 0) and its initial state (default open)."""
        if not isinstance(value, dict):
            self.fail("doors", None, "expected tables [doors.NAME]")
        out: list[DoorDef] = []
        taken: dict[Cell, str] = {}
        for name in sorted(value):
            table = value[name]
            where = f"doors.{name}"
            if not _IDENT.match(name):
                self.fail(where, None, f"door name {name!r}: expected an identifier")
            if not isinstance(table, dict):
                self.fail(where, None, "expected a table with 'cells', 'open_rate', 'close_rate'")
            self.check_keys("door", table, table=where)
            cells: list[Cell] = []
            for item in table["cells"]:
                ok = (
                    isinstance(item, list)
                    and len(item) == 2
                    and all(isinstance(x, int) and not isinstance(x, bool) for x in item)
                )
                if not ok:
                    self.fail(where, "cells", f"expected [row, column] integers, got {item!r}")
                cell = (item[0], item[1])
                if not grid.in_bounds(cell) or not grid.is_free(cell):
                    self.fail(where, "cells", f"{list(cell)} is not a free cell of the map")
                if cell in taken or cell in cells:
                    other = taken.get(cell, name)
                    self.fail(where, "cells", f"{list(cell)} is already a cell of door {other}")
                cells.append(cell)
            if not cells:
                self.fail(where, "cells", "expected a non-empty list of [row, column]")
            if not _connected(cells):
                self.fail(where, "cells", "expected 4-connected cells (one corridor)")
            rates = {}
            for key in ("open_rate", "close_rate"):
                rate = table[key]
                if not (math.isfinite(rate) and 0 < rate <= 1e6):
                    self.fail(where, key, f"expected a rate per minute in (0, 1e6], got {rate}")
                rates[key] = float(rate)
            taken.update((c, name) for c in cells)
            out.append(
                DoorDef(name=name, cells=tuple(cells), open=table.get("open", True), **rates)
            )
        return tuple(out)

    def synth(
        self,
        table: Any,
        robots: tuple[RobotSpec, ...],
        team_task: str | None,
        grid: Grid,
        labels: dict[str, str],
        doors: tuple[DoorDef, ...],
        known_mode: str,
    ) -> Synth:
        """``[synth]``: the robot task's inputs and where the world sets each (docs/synth.md).

        One robot (the game is that robot against the environment), on a map it is given
        (``known = "all"``: the strategy is synthesised on it); every input a proposition of
        its task, no map label, with one source or the adversary; then the game itself when
        the semantics can solve it (realizable, or unrealizable with ``adversary = true``).
        """
        if not isinstance(table, dict):
            self.fail("synth", None, "expected a table")
        self.check_keys("synth", table)
        if len(robots) != 1:
            self.fail(
                "synth",
                None,
                f"a [synth] scenario has {len(robots)} robots",
                expected="exactly one [[robot]]: the game is one robot against the environment",
            )
        if known_mode != "all":
            self.fail(
                "world",
                "known",
                f"a [synth] robot's strategy is synthesised on the map, but known = {known_mode!r}",
                expected='known = "all"',
            )
        task = robots[0].task if robots[0].task is not None else team_task
        if task is None:  # pragma: no cover - robots() refuses a robot without a task
            self.fail("synth", None, "the robot has no task")
        props = set(self.formula_props(task))
        inputs = self.names("synth", "inputs", table["inputs"])
        for name in inputs:
            if name not in props:
                self.fail(
                    "synth",
                    "inputs",
                    f"input {name!r} is not a proposition of the robot's task {task!r}",
                    expected=f"some of {sorted(props)}",
                )
            letters = sorted(k for k, v in labels.items() if v == name)
            if name in grid.propositions():
                self.fail(
                    "labels" if letters else "synth",
                    letters[0] if letters else "inputs",
                    f"map label {name!r} is an input of the task",
                    expected="map labels among the robot's outputs (the environment sets inputs)",
                )
        outputs = None
        if "outputs" in table:
            outputs = self.names("synth", "outputs", table["outputs"])
            both = sorted(set(inputs) & set(outputs))
            stray = sorted(set(outputs) - props)
            missing = sorted(props - set(inputs) - set(outputs))
            if both:
                self.fail(
                    "synth",
                    "outputs",
                    f"proposition {both[0]!r} is both an input and an output",
                    expected="disjoint inputs and outputs",
                )
            if stray or missing:
                what = (
                    f"output {stray[0]!r} is not a proposition of the task"
                    if stray
                    else f"proposition {missing[0]!r} is in neither inputs nor outputs"
                )
                self.fail(
                    "synth",
                    "outputs",
                    what,
                    expected=f"inputs and outputs partitioning {sorted(props)}",
                )
        adversary = bool(table.get("adversary", False))
        given = table.get("source", {})
        if adversary and given:
            self.fail(
                "synth.source",
                None,
                "adversary = true sets every input; a source here would set one twice",
                expected="either adversary = true or one source per input",
            )
        sources = () if adversary else self.sources(given, inputs, doors)
        synth = Synth(
            inputs=tuple(sorted(inputs)), sources=sources, adversary=adversary, outputs=outputs
        )
        check = getattr(self.semantics, "check_synth", None)
        if check is not None:
            try:
                check(task, synth, grid, robots[0].start, doors)
            except SemanticError as error:
                self.fail("synth", "adversary" if adversary else None, error.reason)
        return synth

    def names(self, table: str, key: str, value: list[Any]) -> tuple[str, ...]:
        """A list of distinct proposition names."""
        for name in value:
            if not isinstance(name, str) or not _IDENT.match(name):
                self.fail(table, key, f"expected proposition names, got {name!r}")
        if len(set(value)) != len(value):
            self.fail(table, key, f"{value} names a proposition twice")
        return tuple(value)

    def sources(
        self, given: dict[str, Any], inputs: tuple[str, ...], doors: tuple[DoorDef, ...]
    ) -> tuple[InputSource, ...]:
        """``[synth.source]``: one ``{door = NAME}`` or ``{appear, disappear[, initial]}`` per
        input, in input order."""
        for name in given:
            if name not in inputs:
                self.fail(
                    "synth.source",
                    name,
                    f"a source for {name!r}, which is not an input",
                    expected=f"sources for {sorted(inputs)}",
                )
        out = []
        names = sorted(d.name for d in doors)
        for name in sorted(inputs):
            item = given.get(name)
            if item is None:
                self.fail(
                    "synth",
                    "inputs",
                    f"input {name!r} has no source",
                    expected=f"a [synth.source] {name} = {{ door = ... }} or "
                    "{ appear = ..., disappear = ... }, or adversary = true",
                )
            if not isinstance(item, dict):
                self.fail("synth.source", name, "expected an inline table")
            self.check_keys("source", item, table="synth.source")
            door = item.get("door")
            schedule = "appear" in item or "disappear" in item
            if (door is None) == (not schedule):
                self.fail(
                    "synth.source",
                    name,
                    "expected one source: door = NAME, or appear and disappear",
                )
            if door is not None:
                if door not in names:
                    self.fail(
                        "synth.source",
                        name,
                        f"no door {door!r}",
                        expected=f"one of the [doors] {names}" if names else "a [doors.NAME] table",
                    )
                if "initial" in item:
                    self.fail("synth.source", name, "a door input starts as its door does")
                out.append(InputSource(name=name, door=door))
                continue
            rates = {}
            for key in ("appear", "disappear"):
                if key not in item:
                    self.fail("synth.source", name, f"a schedule needs {key!r} (per tick)")
                rates[key] = self.number("synth.source", name, item[key], 0.0, 1.0)
            out.append(
                InputSource(
                    name=name,
                    appear=rates["appear"],
                    disappear=rates["disappear"],
                    initial=bool(item.get("initial", False)),
                )
            )
        return tuple(out)

    def dice(self, table: Any) -> Dice:
        if not isinstance(table, dict):
            self.fail("dice", None, "expected a table")
        self.check_keys("dice", table)
        try:
            self.semantics.check_csl(table["formula"])
        except SemanticError as error:
            self.fail("dice", "formula", f"bad CSL formula {table['formula']!r}: {error.reason}")
        epsilon = self.number("dice", "epsilon", table.get("epsilon", 1e-4), 1e-12, 0.1)
        return Dice(formula=table["formula"], epsilon=epsilon)


def _is_cell(value: Any) -> bool:
    """``[row, col]`` with two integers (TOML true/false are not numbers here)."""
    return (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(x, int) and not isinstance(x, bool) for x in value)
    )


def _connected(cells: list[Cell]) -> bool:
    todo, seen = [cells[0]], {cells[0]}
    rest = set(cells)
    while todo:
        r, c = todo.pop()
        for n in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            if n in rest and n not in seen:
                seen.add(n)
                todo.append(n)
    return len(seen) == len(rest)
