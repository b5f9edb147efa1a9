"""Run robot minds against the pymunk world in one process (no bus): tests and quick checks."""

from __future__ import annotations

from dataclasses import dataclass

from tlswarm.agents.minds.single import Mind, RobotState, initial_state, step
from tlswarm.wire.messages import Cmd, Obs, Share, Status


@dataclass(frozen=True)
class OfflineTrace:
    """Everything the minds saw and said, tick by tick, and how each robot ended."""

    obs: tuple[tuple[Obs, ...], ...]
    cmds: tuple[tuple[Cmd, ...], ...]
    statuses: tuple[tuple[Status, ...], ...]
    outcomes: dict[int, str]
    ticks: int


def run_offline(scenario, max_ticks: int | None = None) -> OfflineTrace:
    """Step every robot's mind and the world in lockstep, as the processes do over Zenoh.

    Shares travel exactly as on the bus: robot i sees share(k-1) of the robots listed in its
    obs(k).neighbours. The world is imported here, not at module level, so the pure robot code
    never depends on the simulator.
    """
    from tlswarm.sim.world import World, make_noise

    world = World.from_scenario(scenario)
    noise = make_noise(scenario.seed, [r.id for r in scenario.robots])
    wstate, obs = world.reset(noise)
    minds = {r.id: Mind.for_task(r.id, scenario.task_of(r.id)) for r in scenario.robots}
    states: dict[int, RobotState] = {
        i: initial_state(scenario.grid.shape, scenario.belief, scenario.known) for i in minds
    }
    shares: dict[int, Share] = {}
    all_obs, all_cmds, all_status = [], [], []
    limit = scenario.max_ticks if max_ticks is None else max_ticks
    tick = 0
    while True:
        cmds, statuses, new_shares = [], [], {}
        for o in obs:
            inbox = tuple(shares[j] for j in o.neighbours if j in shares) if o.tick > 0 else ()
            states[o.robot], cmd, share, status = step(minds[o.robot], states[o.robot], o, inbox)
            cmds.append(cmd)
            statuses.append(status)
            new_shares[o.robot] = share
        all_obs.append(obs)
        all_cmds.append(tuple(cmds))
        all_status.append(tuple(statuses))
        shares = new_shares
        tick += 1
        if all(c.done for c in cmds) or tick >= limit:
            break
        wstate, obs = world.step(wstate, {c.robot: c.action for c in cmds}, noise)
    outcomes = {s.robot: s.outcome for s in all_status[-1]}
    return OfflineTrace(
        obs=tuple(all_obs),
        cmds=tuple(all_cmds),
        statuses=tuple(all_status),
        outcomes=outcomes,
        ticks=tick,
    )
