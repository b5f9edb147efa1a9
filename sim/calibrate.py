"""DICE calibration: run motion primitives and doors in the pymunk world, estimate CTMDP rates."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.special import gammaincinv

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.dice_layout import LAYOUT
from tlswarm.agents.ctmdp.model import CTMDP
from tlswarm.agents.ctmdp.phases import plan_phases
from tlswarm.agents.minds import dice as dice_robot
from tlswarm.agents.minds.common import action_along
from tlswarm.core.errors import TlswarmError
from tlswarm.core.scenario import Scenario
from tlswarm.sim.world import World, make_noise

KINDS = ("intersection", "corridor", "room")
LEVEL = 0.95


class CalibrationError(TlswarmError):
    """A scenario the calibration cannot run (not the DICE layout, bad counts)."""


@dataclass(frozen=True, kw_only=True)
class RateEstimate:
    """An exponential rate's maximum-likelihood estimate (events / exposure) and its exact
    two-sided Poisson interval (the chi-square / Gamma interval) at ``level``."""

    events: int
    exposure: float  # minutes
    rate: float
    lo: float
    hi: float
    level: float = LEVEL

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def estimate_rate(events: int, exposure: float, *, level: float = LEVEL) -> RateEstimate:
    """Rate of a Poisson process seen ``events`` times in ``exposure`` time units.

    The MLE of an exponential rate from (possibly censored) sojourns is events / total
    exposure. The interval is Garwood's exact one: lower G_k^{-1}(a/2) / T (0 for k = 0),
    upper G_{k+1}^{-1}(1 - a/2) / T, G_k the unit-rate Gamma(k) distribution function; it
    covers the rate with probability >= level for a fixed exposure.
    """
    if isinstance(events, bool) or int(events) != events or events < 0:
        raise CalibrationError(f"events: expected a count >= 0, got {events!r}")
    if not (math.isfinite(exposure) and exposure > 0):
        raise CalibrationError(f"exposure: expected a positive time, got {exposure!r}")
    if not 0 < level < 1:
        raise CalibrationError(f"level: expected a probability in (0, 1), got {level!r}")
    k = int(events)
    alpha = 1.0 - level
    lo = float(gammaincinv(k, alpha / 2)) / exposure if k > 0 else 0.0
    hi = float(gammaincinv(k + 1, 1.0 - alpha / 2)) / exposure
    return RateEstimate(
        events=k, exposure=float(exposure), rate=k / exposure, lo=lo, hi=hi, level=level
    )


# ---- the pymunk experiments ----------------------------------------------------------------


def kind_of(region: str) -> str:
    """A region's motion class: intersection, corridor (two ends) or room (a dead end)."""
    return dice.region_kind(region)


@dataclass(frozen=True, kw_only=True)
class Primitive:
    """One executed go_X: the region left, its class, the target, the region entered, the
    minutes it took and how many other neighbours the region has (where a slip can go)."""

    region: str
    kind: str
    target: str
    entered: str
    minutes: float
    others: int


def check_dice(scenario: Scenario) -> None:
    """The calibration drives the DICE layout: refuse any other map (located)."""
    from tlswarm.agents.ctmdp.dice_layout import check_world

    free = [(int(r), int(c)) for r, c in np.argwhere(scenario.grid.free).tolist()]
    cells = {d.name: tuple((int(c[0]), int(c[1])) for c in d.cells) for d in scenario.doors}
    problem = check_world(free, cells)
    if problem is not None:
        raise CalibrationError(problem, where=scenario.source, expected="the DICE scenario")
    if len(scenario.robots) != 1:
        raise CalibrationError(
            f"{len(scenario.robots)} robots", where=scenario.source, expected="one robot"
        )


def run_primitives(scenario: Scenario, *, primitives: int, seed: int) -> list[Primitive]:
    """``primitives`` motion primitives executed in a row by the scenario's robot in its
    pymunk world without doors (its [motion] variability, seed ``seed``).

    A random walk over regions: each primitive is go_X to a uniformly drawn neighbour X,
    not the region just left when there is another (the policies drive on; a room's only
    way out is back), driven as the DICE robot drives it (``minds.dice.drive``). Its time
    is from the tick the robot's cell entered the region to the tick it entered another
    (the first, from the start cell, is not counted).
    """
    check_dice(scenario)
    if primitives < 1:
        raise CalibrationError(f"primitives: expected >= 1, got {primitives}")
    world = dataclasses.replace(World.from_scenario(scenario.with_overrides(seed=seed)), doors=())
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
    noise = make_noise(seed, [scenario.robots[0].id])
    rid = scenario.robots[0].id
    state, obs = world.reset(noise)
    minutes = world.control_period / 60.0
    cell = obs[0].cell
    region = LAYOUT.region_of[cell]
    came: str | None = None
    out: list[Primitive] = []

    def pick(region: str, came: str | None) -> str:
        options = [x for x in dice.neighbours(region) if x != came] or list(dice.neighbours(region))
        return options[int(rng.integers(len(options)))]

    target = pick(region, came)
    via = cell == dice_robot.waypoint(LAYOUT, region)
    start = 0
    tick = 0
    while len(out) < primitives:
        path = dice_robot.drive(LAYOUT, cell, region, via, target) or (cell,)
        state, obs = world.step(state, {rid: action_along(path)}, noise)
        tick += 1
        cell = obs[0].cell
        now = LAYOUT.region_of[cell]
        if now != region:
            # the first sojourn began at the start cell, not on entering: it is not counted
            first = came is None
            if not first:
                out.append(
                    Primitive(
                        region=region,
                        kind=kind_of(region),
                        target=target,
                        entered=now,
                        minutes=(tick - start) * minutes,
                        others=len(dice.neighbours(region)) - 1,
                    )
                )
            came, region, start, via = region, now, tick, False
            target = pick(region, came)
        via = via or cell == dice_robot.waypoint(LAYOUT, region)
    return out


@dataclass(frozen=True, kw_only=True)
class DoorCounts:
    """One door watched tick by tick: its openings and closings and the minutes it spent
    closed and open."""

    name: str
    openings: int
    closings: int
    closed_minutes: float
    open_minutes: float


def run_doors(scenario: Scenario, *, minutes: float, seeds: Sequence[int]) -> list[DoorCounts]:
    """Every door of the scenario's pymunk world run for ``minutes`` per seed (the robot
    stays): its openings and closings at their exact times (``World.door_switches``, the
    world's own chains) and the minutes it spent closed and open.

    The exact times, not the per-tick states the robot sees: a door that closes and opens
    again within one control period is missed tick by tick, which biases the rates low by
    about rate x period / 2 (3 % for d5 at 20/3 s), and the CTMDP's rates are continuous-time.
    """
    check_dice(scenario)
    if not scenario.doors:
        return []
    if not (math.isfinite(minutes) and minutes > 0):
        raise CalibrationError(f"door minutes: expected a positive time, got {minutes!r}")
    names = sorted(d.name for d in scenario.doors)
    opened = dict.fromkeys(names, 0)
    closed = dict.fromkeys(names, 0)
    t_closed = dict.fromkeys(names, 0.0)
    t_open = dict.fromkeys(names, 0.0)
    rid = scenario.robots[0].id
    for seed in seeds:
        world = World.from_scenario(scenario.with_overrides(seed=int(seed)))
        period = world.control_period / 60.0
        ticks = max(1, round(minutes / period))
        noise = make_noise(int(seed), [rid])
        state, _ = world.reset(noise)
        start = dict(zip([d.name for d in world.doors], state.doors, strict=True))
        for _ in range(ticks):
            state, _ = world.step(state, {rid: "stay"}, noise)
        end = ticks * period
        last = dict.fromkeys(names, 0.0)
        now_open = dict(start)
        for at, name, is_open in world.door_switches:
            if at > end:
                break
            spent = at - last[name]
            if is_open:  # it was closed until now
                opened[name] += 1
                t_closed[name] += spent
            else:
                closed[name] += 1
                t_open[name] += spent
            last[name], now_open[name] = at, is_open
        for name in names:  # the sojourn the run ends in: exposure without an event
            if now_open[name]:
                t_open[name] += end - last[name]
            else:
                t_closed[name] += end - last[name]
    return [
        DoorCounts(
            name=n,
            openings=opened[n],
            closings=closed[n],
            closed_minutes=t_closed[n],
            open_minutes=t_open[n],
        )
        for n in names
    ]


# ---- the calibrated model ------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Calibration:
    """The CTMDP's rates as estimated from the world (per minute, with intervals).

    ``success[kind]``: go_X reaching X from a region of that class; ``slip[kind]``: drifting
    to one given other neighbour instead (the model's FAILURE_FRACTION * success);
    ``doors[name] = (open_rate, close_rate)``: closed -> open and open -> closed.
    """

    success: Mapping[str, RateEstimate]
    slip: Mapping[str, RateEstimate]
    doors: Mapping[str, tuple[RateEstimate, RateEstimate]]
    primitives: int
    door_minutes: float

    def to_json(self) -> dict[str, Any]:
        return {
            "unit": "per minute",
            "level": LEVEL,
            "primitives": self.primitives,
            "door_minutes": self.door_minutes,
            "success": {k: v.to_json() for k, v in self.success.items()},
            "slip": {k: v.to_json() for k, v in self.slip.items()},
            "doors": {
                name: {"open_rate": o.to_json(), "close_rate": c.to_json()}
                for name, (o, c) in self.doors.items()
            },
        }


def estimate(
    prims: Sequence[Primitive], doors: Sequence[DoorCounts], *, door_minutes: float = 0.0
) -> Calibration:
    """Rates from the experiments' counts and exposures (``estimate_rate`` each).

    A primitive is an exponential race: its sojourn is exposure for every way out, success
    counts when it entered its target, a slip when it entered another region, neither when
    it was cut off (``entered`` is its own region: censored); a slip's
    exposure is sojourn x the number of other neighbours (one rate per other neighbour).
    """
    success: dict[str, RateEstimate] = {}
    slip: dict[str, RateEstimate] = {}
    for kind in KINDS:
        mine = [p for p in prims if p.kind == kind]
        if not mine:
            raise CalibrationError(f"no motion primitive left a region of class {kind}")
        exposure = sum(p.minutes for p in mine)
        hits = sum(p.entered == p.target for p in mine)
        success[kind] = estimate_rate(hits, exposure)
        slip_exposure = sum(p.minutes * p.others for p in mine)
        # a primitive still in its region (entered == region) was cut off: exposure only
        misses = sum(p.entered not in (p.target, p.region) for p in mine)
        # a room has no other neighbour: it cannot slip, its slip rate is 0 by construction
        slip[kind] = (
            estimate_rate(misses, slip_exposure)
            if slip_exposure > 0
            else RateEstimate(events=0, exposure=0.0, rate=0.0, lo=0.0, hi=0.0)
        )
    out_doors = {
        d.name: (
            estimate_rate(d.openings, d.closed_minutes),
            estimate_rate(d.closings, d.open_minutes),
        )
        for d in doors
    }
    return Calibration(
        success=success,
        slip=slip,
        doors=out_doors,
        primitives=len(prims),
        door_minutes=door_minutes,
    )


def calibrate(
    scenario: Scenario, *, primitives: int = 3000, door_minutes: float = 2000.0, seed: int = 0
) -> Calibration:
    """Run the motion primitives and the doors in the scenario's pymunk world; the rates."""
    prims = run_primitives(scenario, primitives=primitives, seed=seed)
    # door runs in a few independent worlds of their own seeds (the chains are the world's)
    seeds = [seed * 10 + k + 1 for k in range(4)]
    counts = run_doors(scenario, minutes=door_minutes / len(seeds), seeds=seeds)
    return estimate(prims, counts, door_minutes=door_minutes)


def calibrated_dice(cal: Calibration, doors: tuple[str, ...]) -> CTMDP:
    """The DICE CTMDP (``dice.build_dice``) with the calibrated rates: success by region
    class, slip per other open neighbour, each door's two rates."""
    missing = [d for d in doors if d in dice.DOORS and d not in cal.doors]
    if missing:
        raise CalibrationError(f"doors {missing} were not calibrated (not in the scenario)")
    try:
        rates = dice.DiceRates(
            success={k: cal.success[k].rate for k in dice.KINDS},
            slip={k: cal.slip[k].rate for k in dice.KINDS},
            doors={d: (cal.doors[d][0].rate, cal.doors[d][1].rate) for d in cal.doors},
        )
        return dice.build_dice(doors, rates=rates)
    except dice.NoWayOut as error:
        raise CalibrationError(f"{error}: none was ever observed") from None


def plan_for(model: CTMDP, formula: str, epsilon: float = 1e-4) -> dice_robot.Plan:
    """The DICE robot's plan for ``formula`` on ``model`` (as ``minds.dice.synthesise``
    builds it on the hand-set model)."""
    return dice_robot.plan_of(model, formula, plan_phases(model, formula, epsilon=epsilon))


def calibrated_mind(scenario: Scenario, model: CTMDP, plan: dice_robot.Plan) -> dice_robot.DiceMind:
    """The scenario's DICE robot executing ``plan`` (synthesised on the calibrated model)."""
    mind = dice_robot.DiceMind.build(scenario, scenario.robots[0].id)
    if model.n_states != mind.model.n_states:
        raise CalibrationError(
            f"the calibrated model has {model.n_states} states, the robot's {mind.model.n_states}"
        )
    s0 = model.initial
    start = float(plan.chains[0][s0] if len(plan.phases) > 1 else plan.values[s0])
    return dataclasses.replace(mind, model=model, plan=plan, start_value=start)
