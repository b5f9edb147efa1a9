"""Minds against the pymunk world in one process (no bus), as the processes run them."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from tlswarm.agents.minds.base import Mind
from tlswarm.agents.minds.noisy import DEFAULT_BELIEFS, NoisyMind, NoisyState
from tlswarm.agents.minds.select import mind_for
from tlswarm.agents.minds.team import team_distribution
from tlswarm.core.grid import Cell
from tlswarm.core.scenario import Scenario
from tlswarm.sim.jam import Jam, JamWatch
from tlswarm.sim.sensing import Sensor
from tlswarm.sim.world import World, make_noise
from tlswarm.wire.messages import Cmd, Obs, Reading, Share, Status


@dataclass(frozen=True)
class Served:
    """One served request: the tick whose Obs reports it, the event, its cell, its servers."""

    tick: int
    event: str
    cell: Cell
    robots: tuple[int, ...]


@dataclass(frozen=True)
class Trace:
    """Every message of the run, tick by tick, the served requests, how each robot ended, and
    each mind's last state; ``jam`` when the run ended jammed (sim/jam.py), as the sim ends it."""

    obs: tuple[tuple[Obs, ...], ...]
    cmds: tuple[tuple[Cmd, ...], ...]
    shares: tuple[tuple[Share, ...], ...]
    statuses: tuple[tuple[Status, ...], ...]
    served: tuple[Served, ...]
    outcomes: dict[int, str]
    reasons: dict[int, str]
    ticks: int
    states: Mapping[int, Any]
    jam: Jam | None = None

    @property
    def outcome(self) -> str:
        """The run's outcome as the run summary names it: "jammed", "satisfied" (every
        stepped robot satisfied) or "unsatisfied"."""
        if self.jam is not None:
            return "jammed"
        if self.outcomes and all(o == "satisfied" for o in self.outcomes.values()):
            return "satisfied"
        return "unsatisfied"

    def word(self) -> tuple[str, ...]:
        """The global word: served events in tick order, one tick's by lowest robot id."""
        return tuple(s.event for s in sorted(self.served, key=lambda s: (s.tick, s.robots[0])))


class OwnCellExact(Sensor):
    """The simulator's sensor, but the robot's own cell read exactly (the chapter-5 model's
    assumption, docs/momdp.md); other cells keep their noise, drawn from the same stream."""

    def read(self, cell: Cell, rng: Any) -> tuple[Reading, ...]:
        noisy = super().read(cell, rng)
        exact = {r.cell: r for r in self.exact(cell)}
        return tuple(exact[r.cell] if tuple(r.cell) == tuple(cell) else r for r in noisy)


def minds_of(scenario: Scenario) -> dict[int, Mind[Any]]:
    """Every robot's mind as the robot processes build it (``minds.select.mind_for``)."""
    distribution = team_distribution(scenario) if scenario.team() else None
    return {r.id: mind_for(scenario, r.id, distribution=distribution) for r in scenario.robots}


def _world(scenario: Scenario, own_cell_exact: bool) -> World:
    world = World.from_scenario(scenario)
    if own_cell_exact:
        world.sensor = OwnCellExact(world.grid, world.sensing, world.propositions)
    return world


def run(
    scenario: Scenario,
    max_ticks: int | None = None,
    *,
    minds: Mapping[int, Mind[Any]] | None = None,
    fail: Mapping[int, Sequence[int]] | None = None,
    on_tick: Callable[[int], None] | None = None,
    own_cell_exact: bool = False,
) -> Trace:
    """Step the minds and the world in lockstep, exactly as the processes do over the bus.

    ``minds``: robot id -> mind (default: every robot's, ``minds_of``); robots without one
    stay put and send nothing. Robot i sees share(k-1) of the robots in obs(k).neighbours
    only. ``fail`` maps a tick to robots declared failed at that tick (as the sim does when a
    robot dies): they send no Cmd for it and hold still from then on. ``own_cell_exact``: the
    sensor reads each robot's own cell exactly (``OwnCellExact``). The run ends when every
    stepped robot is done, none is left, when no robot made progress for the scenario's
    ``jam_ticks`` while a stepped robot is not done (``Trace.jam``), or at ``max_ticks``
    (default: the scenario's), in the sim's order.
    """
    fail = dict(fail or {})
    world = _world(scenario, own_cell_exact)
    noise = make_noise(scenario.seed, [r.id for r in scenario.robots])
    wstate, obs = world.reset(noise)
    watch = JamWatch.start(scenario.jam_ticks, wstate)
    jam: Jam | None = None
    minds = dict(minds_of(scenario) if minds is None else minds)
    states = {i: m.initial() for i, m in minds.items()}
    idle = {r.id: "stay" for r in scenario.robots if r.id not in minds}
    shares: dict[int, Share] = {}
    all_obs: list[tuple[Obs, ...]] = []
    all_cmds: list[tuple[Cmd, ...]] = []
    all_shares: list[tuple[Share, ...]] = []
    all_status: list[tuple[Status, ...]] = []
    served: list[Served] = []
    last_status: dict[int, Status] = {}
    limit = scenario.max_ticks if max_ticks is None else max_ticks
    tick = 0
    while True:
        dying = set(fail.get(tick, ()))
        cmds, statuses, new_shares = [], [], {}
        for o in obs:
            if o.robot in dying or o.robot not in minds:
                continue
            inbox = tuple(shares[j] for j in o.neighbours if j in shares) if o.tick > 0 else ()
            states[o.robot], cmd, share, status = minds[o.robot].step(states[o.robot], o, inbox)
            cmds.append(cmd)
            statuses.append(status)
            new_shares[o.robot] = share
            last_status[o.robot] = status
        all_obs.append(obs)
        all_cmds.append(tuple(cmds))
        all_shares.append(tuple(new_shares.values()))
        all_status.append(tuple(statuses))
        shares = new_shares
        tick += 1
        if on_tick is not None:
            on_tick(tick)
        done = bool(cmds) and all(c.done for c in cmds)
        # The world takes this tick's commands even on the last tick: what they served and
        # who failed at it count.
        wstate, obs = world.step(
            wstate,
            {**idle, **{c.robot: c.action for c in cmds}},
            noise,
            fail=sorted(dying),
            serve={c.robot: c.serve for c in cmds},
        )
        served.extend(
            Served(tick=wstate.tick, event=s.event, cell=s.cell, robots=s.robots)
            for s in wstate.services
        )
        watch, jam = watch.observe(wstate, {c.robot: c.done for c in cmds})
        if done or not cmds:
            jam = None
            break
        if jam is not None or tick >= limit:
            break
    failed = set(wstate.failed)
    return Trace(
        obs=tuple(all_obs),
        cmds=tuple(all_cmds),
        shares=tuple(all_shares),
        statuses=tuple(all_status),
        served=tuple(served),
        outcomes={i: _outcome(i, failed, last_status) for i in minds},
        reasons={i: last_status[i].reason if i in last_status else "" for i in minds},
        ticks=tick,
        states=states,
        jam=jam,
    )


def _outcome(robot: int, failed: set[int], last: Mapping[int, Status]) -> str:
    if robot in failed:
        return "failed"
    return last[robot].outcome if robot in last else "undecided"


@dataclass(frozen=True)
class LoneRun:
    """One chapter-5 robot alone in the pymunk world: the outcome, ticks and what it said."""

    outcome: str
    ticks: int
    probability: float | None
    cmds: tuple[Cmd, ...]
    statuses: tuple[Status, ...]
    true_placement: int | None


def run_lone(
    scenario: Scenario,
    *,
    robot: int = 0,
    seed: int | None = None,
    horizon: int | None = None,
    max_beliefs: int = DEFAULT_BELIEFS,
    max_ticks: int | None = None,
) -> LoneRun:
    """Robot ``robot`` alone with the chapter-5 mind (``horizon``, ``max_beliefs``) and a
    sensor that reads its own cell exactly; the other robots stay put. ``true_placement`` is
    the placement of the uncertain propositions the map really has (its index in the mind's
    ``Hidden``), to judge the reported probability against."""
    scenario = scenario if seed is None else scenario.with_overrides(seed=seed)
    mind = NoisyMind.build(scenario, robot, horizon=horizon, max_beliefs=max_beliefs)
    trace = run(scenario, max_ticks, minds={robot: mind}, own_cell_exact=True)
    cmds = tuple(c for tick in trace.cmds for c in tick)
    statuses = tuple(s for tick in trace.statuses for s in tick)
    state: NoisyState = trace.states[robot]
    return LoneRun(
        outcome=statuses[-1].outcome,
        ticks=len(cmds),
        probability=state.probability,
        cmds=cmds,
        statuses=statuses,
        true_placement=true_placement(scenario, mind),
    )


def true_placement(scenario: Scenario, mind: NoisyMind) -> int | None:
    """The index of the placement in ``mind.hidden`` that the scenario's map really has."""
    hidden, truth = mind.hidden, None
    for h in range(hidden.size):
        placed = all(
            (hidden.props[p] in scenario.grid.labels_at(c)) == bool(hidden.holds[h, k, p])
            for k, c in enumerate(hidden.cells)
            for p in range(len(hidden.props))
        )
        if placed:
            truth = h
    return truth
