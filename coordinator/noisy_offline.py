"""A lone chapter-5 robot against the pymunk world, in one process (no bus): tests, benchmarks."""

from __future__ import annotations

from dataclasses import dataclass

from tlswarm.agents.minds.noisy import DEFAULT_BELIEFS, NoisyMind, initial_state, step
from tlswarm.core.scenario import Scenario
from tlswarm.sim.sensing import Sensor
from tlswarm.sim.world import World, make_noise
from tlswarm.wire.messages import Cmd, Status


@dataclass(frozen=True)
class NoisyRun:
    """One chapter-5 run in the pymunk world: the outcome, ticks and what the robot said."""

    outcome: str
    ticks: int
    probability: float | None
    cmds: tuple[Cmd, ...]
    statuses: tuple[Status, ...]
    true_placement: int | None


def run_world(
    scenario: Scenario,
    *,
    robot: int = 0,
    seed: int | None = None,
    horizon: int | None = None,
    max_beliefs: int = DEFAULT_BELIEFS,
    max_ticks: int | None = None,
) -> NoisyRun:
    """Robot ``robot`` alone with its chapter-5 step against the pymunk world (no bus).

    Its sensor reads the robot's own cell exactly (the model's assumption, see
    docs/momdp.md); other cells keep the simulator's noise, drawn from the same stream.
    """

    class _OwnCellExact(Sensor):
        def read(self, cell, rng):
            noisy = super().read(cell, rng)
            exact = {r.cell: r for r in self.exact(cell)}
            return tuple(exact[r.cell] if tuple(r.cell) == tuple(cell) else r for r in noisy)

    scenario = scenario if seed is None else scenario.with_overrides(seed=seed)
    world = World.from_scenario(scenario)
    world.sensor = _OwnCellExact(world.grid, world.sensing, world.propositions)
    noise = make_noise(scenario.seed, [r.id for r in scenario.robots])
    mind = NoisyMind.for_scenario(scenario, robot, horizon=horizon, max_beliefs=max_beliefs)
    state = initial_state(mind, scenario.grid.shape, scenario.belief, scenario.known)
    wstate, obs = world.reset(noise)
    others = {r.id: "stay" for r in scenario.robots if r.id != robot}
    cmds, statuses = [], []
    limit = scenario.max_ticks if max_ticks is None else max_ticks
    while True:
        mine = next(o for o in obs if o.robot == robot)
        state, cmd, _, status = step(mind, state, mine, ())
        cmds.append(cmd)
        statuses.append(status)
        if cmd.done or len(cmds) >= limit:
            break
        wstate, obs = world.step(wstate, {robot: cmd.action, **others}, noise)
    truth = None
    hidden = mind.hidden
    for h in range(hidden.size):
        placed = all(
            (hidden.props[p] in scenario.grid.labels_at(c)) == bool(hidden.holds[h, k, p])
            for k, c in enumerate(hidden.cells)
            for p in range(len(hidden.props))
        )
        if placed:
            truth = h
    return NoisyRun(
        outcome=statuses[-1].outcome,
        ticks=len(cmds),
        probability=state.probability,
        cmds=tuple(cmds),
        statuses=tuple(statuses),
        true_placement=truth,
    )
