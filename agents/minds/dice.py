"""The DICE robot's pure step: cell and doors -> CTMDP state -> the synthesised policy's move."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import ClassVar

import numpy as np

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.dice_layout import LAYOUT, DiceLayout, check_world, route
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError
from tlswarm.agents.ctmdp.phases import Phase, chain_value, plan_phases
from tlswarm.agents.ctmdp.synthesis import Policy
from tlswarm.agents.minds.base import MindKind, StepResult
from tlswarm.agents.minds.common import action_along, capped, cell_of, verdict_of
from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import Cell
from tlswarm.core.scenario import Scenario
from tlswarm.wire.messages import Action, Cmd, Door, Obs, Outcome, Share, Status

# Clock slack when comparing elapsed minutes with the bound (ticks * period is a float sum).
TIME_SLACK = 1e-9


class DiceError(TlswarmError):
    """A DICE scenario the robot cannot execute (map, doors or formula do not fit the model)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class Plan:
    """What the checker gives the robot: the phases of the task and the first one's fields.

    ``phases``: the outer operator, then each operator nested in the previous one's goal
    (``ctmdp.phases.plan_phases``: reset clocks). ``policy`` ... ``target`` repeat the first
    phase (until queries ``safe U<=bound goal``: the operands' truth sets; long-run queries:
    ``target``, bound inf). ``chains[i]``: per state, the probability of completing the until
    phases from the i-th on, by executing them (``phases.chain_value``).
    """

    formula: str
    policy: Policy
    values: np.ndarray
    bound: float
    safe: np.ndarray | None = None
    goal: np.ndarray | None = None
    target: np.ndarray | None = None
    fallback: tuple[str, ...]  # the first action of each state: where the policy says None
    phases: tuple[Phase, ...]
    chains: tuple[np.ndarray, ...]


_PLANS: dict[tuple[tuple[str, ...], str, float], tuple[CTMDP, Plan]] = {}


def synthesise(doors: tuple[str, ...], formula: str, epsilon: float) -> tuple[CTMDP, Plan]:
    """The DICE CTMDP of ``doors`` and the phases for ``formula`` (memoised: it is pure)."""
    key = (doors, formula, epsilon)
    if key not in _PLANS:
        model = dice.build_dice(doors)
        try:
            phases = plan_phases(model, formula, epsilon=epsilon)
        except CTMDPError as exc:
            raise DiceError(f"[dice] formula {formula!r}: {exc.what}") from None
        _PLANS[key] = (model, plan_of(model, formula, phases))
    return _PLANS[key]


def plan_of(model: CTMDP, formula: str, phases: tuple[Phase, ...]) -> Plan:
    """The robot's plan for ``formula`` from its synthesised ``phases`` on ``model``."""
    first = phases[0]
    return Plan(
        formula=formula,
        policy=first.policy,
        values=first.values,
        bound=first.bound,
        safe=first.safe,
        goal=first.goal,
        target=first.target,
        fallback=tuple(model.pair_name(int(k)) for k in model.pair_ptr[:-1]),
        phases=phases,
        chains=tuple(chain_value(model, phases[i:]) for i in range(len(phases))),
    )


@dataclass(frozen=True, eq=False)
class DiceMind:
    """What a DICE robot is given at launch: the layout, its modelled doors and the plan."""

    kind: ClassVar[MindKind] = "dice"
    transposable: ClassVar[bool] = False  # its states are regions of the fixed DICE layout

    robot: int
    layout: DiceLayout
    doors: tuple[str, ...]  # the doors the CTMDP models, in dice.DOOR_NAMES order (bit order)
    door_at: Mapping[Cell, str]  # the cell Obs reports a door at -> its name
    model: CTMDP
    plan: Plan
    minutes_per_tick: float
    start_value: float

    @classmethod
    def build(cls, scenario: Scenario, robot: int) -> DiceMind:
        """Robot ``robot``'s mind: the policy synthesised for the scenario's [dice] formula."""
        s = scenario
        if s.dice is None:
            raise DiceError("the scenario has no [dice] table", where=s.source)
        door_cells = {d.name: tuple((int(c[0]), int(c[1])) for c in d.cells) for d in s.doors}
        rates = {d.name: (d.open_rate, d.close_rate) for d in s.doors}
        free = [(int(r), int(c)) for r, c in np.argwhere(s.grid.free).tolist()]
        problem = check_world(free, door_cells, rates)
        if problem is not None:
            raise DiceError(f"{s.source}: [dice]: {problem}")
        doors = tuple(n for n in dice.DOOR_NAMES if n in door_cells)
        model, plan = synthesise(doors, s.dice.formula, s.dice.epsilon)
        start = (int(s.robots[robot].start[0]), int(s.robots[robot].start[1]))
        open_at_start = {d.name for d in s.doors if d.open}
        bits = sum(1 << i for i, n in enumerate(doors) if n in open_at_start)
        s0 = dice.state_index(LAYOUT.region_of[start], bits, len(doors))
        return cls(
            robot=robot,
            layout=LAYOUT,
            doors=doors,
            door_at=MappingProxyType({door_cells[n][0]: n for n in doors}),
            model=model,
            plan=plan,
            minutes_per_tick=float(s.control_period) / 60.0,
            # a nested task: the probability of completing every phase (phases.chain_value)
            start_value=float(plan.chains[0][s0] if len(plan.phases) > 1 else plan.values[s0]),
        )

    def initial(self) -> DiceState:
        return DiceState()

    def step(self, state: DiceState, obs: Obs, inbox: tuple[Share, ...]) -> StepResult[DiceState]:
        return step(self, state, obs, inbox)


@dataclass(frozen=True, eq=False)
class DiceState:
    """The robot's memory: its region, whether it passed the region's waypoint, the outcome."""

    region: str | None = None
    via: bool = False  # an intersection's centre / a room's far end reached since entering
    outcome: Outcome = "running"
    reason: str = ""
    decided_tick: int | None = None
    phase: int = 0  # the phase being executed (plan.phases)
    phase_tick: int = 0  # the tick it began: its clock is reset there
    phase_value: float | None = None  # plan.chains[phase] where it began (None: phase 0)


def ctmdp_state(mind: DiceMind, cell: Cell, doors: tuple[Door, ...]) -> int:
    """The CTMDP state of a robot at ``cell`` seeing ``doors`` (a door not seen: open)."""
    seen = {tuple(d.cell): d.open for d in doors}
    bits = 0
    for i, name in enumerate(mind.doors):
        if seen.get(mind.layout.door_cells(name)[0], True):
            bits |= 1 << i
    return dice.state_index(mind.layout.region_of[cell], bits, len(mind.doors))


def choose(mind: DiceMind, state: int, remaining: float, phase: int = 0) -> str:
    """Phase ``phase``'s action in ``state`` with ``remaining`` minutes of its bound left."""
    action = mind.plan.phases[phase].policy.action(state, remaining)
    return mind.plan.fallback[state] if action is None else action


def waypoint(layout: DiceLayout, region: str) -> Cell | None:
    """Where a robot passes before leaving a region: an intersection's centre, a room's end."""
    if region in dice.INTERSECTIONS:
        return layout.centre(region)
    if len(dice.CORRIDORS[region]) == 1:
        return layout.far_end(region)
    return None


def drive(layout: DiceLayout, cell: Cell, region: str, via: bool, target: str) -> tuple[Cell, ...]:
    """The cells from ``cell`` to region ``target`` through ``region`` (its waypoint first
    unless ``via``): the route the motion primitive go_target follows."""
    inside = layout.cells[region]
    goal = layout.cells[target]
    point = waypoint(layout, region)
    if point is not None and not via and cell != point:
        first = route(layout, cell, inside, [point])
        return first + route(layout, point, (*inside, *goal), goal)[1:]
    return route(layout, cell, (*inside, *goal), goal)


def step(
    mind: DiceMind, state: DiceState, obs: Obs, inbox: tuple[Share, ...]
) -> StepResult[DiceState]:
    """One tick: judge the outcome on the CTMDP state, then drive the policy's go_X."""
    cell = cell_of(obs)
    region = mind.layout.region_of[cell]
    via = state.via if region == state.region else False
    via = via or cell == waypoint(mind.layout, region)
    state = replace(state, region=region, via=via)
    s = ctmdp_state(mind, cell, obs.doors)
    state, remaining = _judge(mind, state, s, region, obs)
    path: tuple[Cell, ...] = (cell,)
    action: Action = "stay"
    choice = ""
    if state.outcome == "running":
        choice = choose(mind, s, remaining, state.phase)
        if choice.startswith("go_"):
            path = drive(mind.layout, cell, region, via, choice[3:]) or (cell,)
        action = action_along(path)
    done = state.outcome != "running"
    verdict = verdict_of(state.outcome)
    n = len(mind.plan.phases)
    if done:
        reason = state.reason
    elif math.isfinite(remaining):
        reason = f"{region}: {choice}, {remaining:.3f} min left"
    else:
        reason = f"{region}: {choice}"
    if n > 1 and not done:
        reason = f"phase {state.phase + 1}/{n} from tick {state.phase_tick}: {reason}"
    value = mind.start_value if state.phase_value is None else state.phase_value
    status = Status(
        tick=obs.tick,
        robot=mind.robot,
        dfa_state=s,  # the CTMDP state (region x door bits), docs/dice.md
        verdict=verdict,
        outcome=state.outcome,
        mode="plan" if not done else "idle",
        plan=capped(path),
        reason=reason,
        probability=round(value, 6),
    )
    cmd = Cmd(tick=obs.tick, robot=mind.robot, action=action, done=done)
    return state, cmd, Share(tick=obs.tick, robot=mind.robot, cells=()), status


def _judge(
    mind: DiceMind, state: DiceState, s: int, region: str, obs: Obs
) -> tuple[DiceState, float]:
    """The outcome on CTMDP state ``s``, phase by phase: entering an until phase's goal
    starts the next phase with its clock reset at this tick (the seed's reset event) and is
    judged again there; the last phase's goal satisfies the task. Returns the state and the
    current phase's remaining minutes."""
    phases = mind.plan.phases
    n = len(phases)
    while True:
        ph = phases[state.phase]
        elapsed = (obs.tick - state.phase_tick) * mind.minutes_per_tick
        remaining = ph.bound - elapsed
        if state.outcome != "running" or ph.goal is None or ph.safe is None:
            return state, remaining
        tag = f"phase {state.phase + 1}/{n}: " if n > 1 else ""
        if ph.goal[s]:
            if state.phase + 1 < n:
                nxt = state.phase + 1
                value = float(mind.plan.chains[nxt][s])
                state = replace(state, phase=nxt, phase_tick=obs.tick, phase_value=value)
                continue
            total = obs.tick * mind.minutes_per_tick
            where = f"goal reached in {region} at {elapsed:.3f} min"
            if n > 1:
                where += f" ({total:.3f} min in all)"
            state = _decide(state, "satisfied", tag + where, obs)
        elif not ph.safe[s]:
            state = _decide(
                state, "unsatisfiable", f"{tag}entered {region}, outside the safe set", obs
            )
        elif remaining <= TIME_SLACK:
            state = _decide(state, "unsatisfiable", f"{tag}the bound {ph.bound:g} min passed", obs)
        return state, remaining


def _decide(state: DiceState, outcome: Outcome, reason: str, obs: Obs) -> DiceState:
    return replace(state, outcome=outcome, reason=reason, decided_tick=obs.tick)
