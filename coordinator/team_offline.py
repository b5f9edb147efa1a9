"""Run a team scenario's robots and the pymunk world in one process (no bus): tests, benchmarks."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from tlswarm.agents.minds.team import agent_for, team_distribution
from tlswarm.wire.messages import Cmd, Obs, Share, Status


@dataclass(frozen=True)
class Served:
    """One served request: the tick whose Obs reports it, the event, its cell, its servers."""

    tick: int
    event: str
    cell: tuple[int, int]
    robots: tuple[int, ...]


@dataclass(frozen=True)
class TeamTrace:
    """Every message of the run, tick by tick, the served requests, and how each robot ended."""

    obs: tuple[tuple[Obs, ...], ...]
    cmds: tuple[tuple[Cmd, ...], ...]
    shares: tuple[tuple[Share, ...], ...]
    statuses: tuple[tuple[Status, ...], ...]
    served: tuple[Served, ...]
    outcomes: dict[int, str]
    reasons: dict[int, str]
    ticks: int

    def word(self) -> tuple[str, ...]:
        """The global word: served events in tick order, one tick's by lowest robot id."""
        return tuple(s.event for s in sorted(self.served, key=lambda s: (s.tick, s.robots[0])))


def run_team_offline(
    scenario,
    max_ticks: int | None = None,
    *,
    fail: Mapping[int, Sequence[int]] | None = None,
    on_tick: Callable[[int], None] | None = None,
) -> TeamTrace:
    """Step every robot's planner and the world in lockstep, exactly as the processes do.

    Robot i sees share(k-1) of the robots in obs(k).neighbours only. ``fail`` maps a tick to
    robots declared failed at that tick (as the sim does when a robot dies): they send no Cmd
    for it and hold still from then on. The world is imported here so that importing this
    module never pulls in the simulator.
    """
    from tlswarm.sim.world import World, make_noise

    fail = dict(fail or {})
    world = World.from_scenario(scenario)
    noise = make_noise(scenario.seed, [r.id for r in scenario.robots])
    wstate, obs = world.reset(noise)
    distribution = team_distribution(scenario) if scenario.team() else None
    agents = {r.id: agent_for(scenario, r.id, distribution) for r in scenario.robots}
    states = {i: a.state for i, a in agents.items()}
    shares: dict[int, Share] = {}
    all_obs, all_cmds, all_shares, all_status, served = [], [], [], [], []
    last_status: dict[int, Status] = {}
    limit = scenario.max_ticks if max_ticks is None else max_ticks
    tick = 0
    while True:
        dying = set(fail.get(tick, ()))
        cmds, statuses, new_shares = [], [], {}
        for o in obs:
            if o.robot in dying:
                continue
            inbox = tuple(shares[j] for j in o.neighbours if j in shares) if o.tick > 0 else ()
            a = agents[o.robot]
            states[o.robot], cmd, share, status = a.step(a.mind, states[o.robot], o, inbox)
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
        wstate, obs = world.step(
            wstate,
            {c.robot: c.action for c in cmds},
            noise,
            fail=sorted(dying),
            serve={c.robot: c.serve for c in cmds},
        )
        served.extend(
            Served(tick=wstate.tick, event=s.event, cell=s.cell, robots=s.robots)
            for s in wstate.services
        )
        if done or not cmds or tick >= limit:
            break
    failed = set(wstate.failed)
    outcomes = {
        i: "failed" if i in failed else last_status[i].outcome if i in last_status else "undecided"
        for i in agents
    }
    reasons = {i: last_status[i].reason if i in last_status else "" for i in agents}
    return TeamTrace(
        obs=tuple(all_obs),
        cmds=tuple(all_cmds),
        shares=tuple(all_shares),
        statuses=tuple(all_status),
        served=tuple(served),
        outcomes=outcomes,
        reasons=reasons,
        ticks=tick,
    )
