"""A team robot's pure step (chapter 4, teams): its part P_i(L(φ)), serving, joint service.

A mind of ``minds.base``; the joint-service protocol is ``team_deal``, the grid navigation
``team_nav``. The rules (docs/teams.md) in short:

* the robot's local word is the sequence of events the simulator reports it served
  (``Obs.served``); its local DFA is the minimal DFA of P_i(L(φ)) and reads that word;
* it only uses shares of the robots its Obs lists as neighbours, and says which it used
  (``heard`` in its team record, the evidence the range-gating test reads from the log);
* a solo event is served at the nearest known request cell; a joint event by an agreement
  (propose -> accept -> agreed, led by the lowest owner id) between robots in range, met at the
  agreed cell; robots that need partners out of range go to the rally cell (the start cell of
  the lowest-id live robot linked to them by shared events) to re-establish contact;
* with nothing to serve it explores: the nearest frontier cell through known free cells.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from tlswarm.agents.logic.traces import Distribution, EventDFA, distribute
from tlswarm.agents.minds.base import MindKind, StepResult
from tlswarm.agents.minds.common import capped, cell_of, merge, start_knowledge, verdict_in
from tlswarm.agents.minds.team_deal import (
    Deal,
    Heard,
    deal_records,
    follow,
    maintain,
    propose,
    respond,
    team_record,
)
from tlswarm.agents.minds.team_nav import Field, Move, flood, optimistic, rally, stay
from tlswarm.agents.planning.explore import Knowledge
from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import Cell
from tlswarm.core.scenario import Scenario
from tlswarm.wire.messages import Action, Cmd, Obs, Outcome, Reading, Share, Status

Gossip = tuple[int, int, str, Cell]
"""robot -> (tick, local DFA state, outcome, cell): the newest heard, directly or relayed."""


def agent_name(robot: int) -> str:
    """The agent name of a team robot in the distributed alphabet (an identifier)."""
    return f"r{robot}"


def team_distribution(scenario: Scenario) -> Distribution:
    """The scenario's team task distributed over its team robots' services (or refused)."""
    alphabets = {agent_name(i): scenario.robots[i].services for i in scenario.team()}
    task = scenario.team_task
    if task is None:
        raise TlswarmError("the scenario has no [task] formula", where=scenario.source)
    return distribute(task, alphabets, propositions=scenario.propositions())


@dataclass(frozen=True, eq=False)
class TeamMind:
    """What a team robot is given at launch: its id, every team robot's local DFA and homes,
    and the map it knows before sensing."""

    kind: ClassVar[MindKind] = "team"
    transposable: ClassVar[bool] = False  # gossip and deals carry cells of the true map

    robot: int
    task: str
    team: tuple[int, ...]
    owners: Mapping[str, tuple[int, ...]]
    local: Mapping[int, EventDFA]
    homes: Mapping[int, Cell]
    partners: tuple[int, ...]
    group: tuple[int, ...]  # robots connected to this one by shared events, itself included
    zone: float  # rally zone radius: half the smallest comm_range, so robots in it hear each other
    start: Knowledge
    _cache: dict[tuple[int, frozenset[str]], np.ndarray] = field(
        default_factory=dict, repr=False, compare=False
    )

    @classmethod
    def build(
        cls, scenario: Scenario, robot: int, *, distribution: Distribution | None = None
    ) -> TeamMind:
        """Robot ``robot``'s mind; ``distribution``: the team task's, when computed already."""
        team = scenario.team()
        dist = distribution or team_distribution(scenario)
        owners = {e: tuple(ids) for e, ids in scenario.owners().items()}
        mine = set(scenario.robots[robot].services)
        partners = sorted({j for e in mine for j in owners.get(e, ()) if j != robot})
        ranges = [scenario.robots[i].comm_range for i in team]
        # The robots linked to this one through shared events (transitively): only they can
        # ever need each other, so they rally at the start cell of the lowest live one.
        group, todo = {robot}, [robot]
        while todo:
            i = todo.pop()
            for e in scenario.robots[i].services:
                for j in owners.get(e, ()):
                    if j not in group:
                        group.add(j)
                        todo.append(j)
        return cls(
            robot=robot,
            task=str(scenario.team_task),
            team=tuple(team),
            owners=MappingProxyType(owners),
            local=MappingProxyType({i: dist.local[agent_name(i)] for i in team}),
            homes=MappingProxyType({i: scenario.robots[i].start for i in team}),
            partners=tuple(partners),
            group=tuple(sorted(group)),
            zone=min(ranges) / 2.0,
            start=start_knowledge(scenario),
        )

    @property
    def dfa(self) -> EventDFA:
        return self.local[self.robot]

    def initial(self) -> TeamState:
        return TeamState(knowledge=self.start)

    def step(self, state: TeamState, obs: Obs, inbox: tuple[Share, ...]) -> StepResult[TeamState]:
        return step(self, state, obs, inbox)

    def dist(self, robot: int, excluded: frozenset[str]) -> np.ndarray:
        """Fewest events to acceptance from each state of ``robot``'s DFA, avoiding
        ``excluded`` (inf where unreachable). Cached: the DFA never changes."""
        key = (robot, excluded)
        got = self._cache.get(key)
        if got is None:
            dfa = self.local[robot]
            cols = [j for j, e in enumerate(dfa.events) if e not in excluded]
            d = np.full(dfa.num_states, math.inf)
            d[list(dfa.accepting)] = 0.0
            while cols:
                new = np.minimum(d, 1.0 + d[dfa.delta[:, cols]].min(axis=1))
                if np.array_equal(new, d):
                    break
                d = new
            d.setflags(write=False)
            self._cache[key] = got = d
        return got


@dataclass(frozen=True, eq=False)
class TeamState:
    """What a team robot has learnt. ``q`` is None before the first observation."""

    knowledge: Knowledge
    cell: Cell | None = None
    q: int | None = None
    word: tuple[str, ...] = ()
    outcome: Outcome = "running"
    reason: str = ""
    decided_tick: int | None = None
    gossip: Mapping[int, Gossip] = field(default_factory=lambda: MappingProxyType({}))
    neighbours: tuple[int, ...] = ()
    deal: Deal | None = None
    last_action: Action = "stay"


def step(
    mind: TeamMind, state: TeamState, obs: Obs, inbox: tuple[Share, ...]
) -> StepResult[TeamState]:
    """One tick of a team robot; pure (the same inputs give the same outputs)."""
    return _Tick(mind, state, obs, inbox).run()


class _Tick:
    """The working values of one step (a function split into parts, not an object with a life).

    It is the ``team_deal.Tick`` the joint-service protocol reads. One class of ~300 lines
    rather than free functions: its parts (choosing the move, the gossip, the shares) share a
    dozen working values of the tick, which as parameters would be longer than the parts; no
    method is over 40 lines.
    """

    def __init__(self, mind: TeamMind, state: TeamState, obs: Obs, inbox: tuple[Share, ...]):
        self.mind, self.obs, self.tick = mind, obs, obs.tick
        self.me = mind.robot
        near = set(obs.neighbours)
        # Range gating: only shares of listed neighbours, of the previous tick, count.
        shares = sorted(
            (s for s in inbox if s.robot in near and s.robot != self.me and s.tick == obs.tick - 1),
            key=lambda s: s.robot,
        )
        self.heard: Mapping[int, Heard] = {s.robot: Heard.of(s) for s in shares}
        self.near = near
        self.failed = frozenset(obs.failed)
        knowledge = merge(state.knowledge, shares, obs.readings).knowledge
        self.old_knowledge = state.knowledge
        self.knowledge = knowledge
        self.cell: Cell = cell_of(obs)
        dfa = mind.dfa
        q = dfa.initial if state.q is None else state.q
        word = state.word
        for e in obs.served:
            if e in dfa.events:
                q = dfa.step(q, e)
                word = (*word, e)
        self.q: int = q
        self.state = replace(state, knowledge=knowledge, cell=self.cell, q=q, word=word)
        self.deal: Deal | None = state.deal
        self.notes: list[dict[str, Any]] = []
        self.requests: Mapping[str, list[Cell]] = _requests(knowledge)
        self.frontier = knowledge.frontier_mask()
        self._fields: dict[tuple[Cell, bool], Field] = {}

    # -- what the protocol reads ----------------------------------------------------------------
    @property
    def events(self) -> tuple[str, ...]:
        return self.mind.dfa.events

    @property
    def owners(self) -> Mapping[str, tuple[int, ...]]:
        return self.mind.owners

    def field(self, source: Cell, known_only: bool = False) -> Field:
        key = (source, known_only)
        if key not in self._fields:
            passable = self.knowledge.free if known_only else optimistic(self.knowledge)
            self._fields[key] = flood(passable, source)
        return self._fields[key]

    def excluded(self, robot: int) -> frozenset[str]:
        """Events ``robot`` can no longer count on: owned by a failed robot, or (once nothing
        is left to explore) without a known request."""
        out = {e for e in self.mind.local[robot].events if set(self.mind.owners[e]) & self.failed}
        if robot == self.me and not self.frontier.any():
            out |= {e for e in self.mind.dfa.events if not self.requests.get(e)}
        return frozenset(out)

    def progress(self, robot: int, q: int, event: str, excluded: frozenset[str]) -> bool:
        dfa = self.mind.local[robot]
        d = self.mind.dist(robot, excluded)
        return bool(d[dfa.step(q, event)] < d[q])

    def harmless(self, robot: int, q: int, event: str) -> bool:
        dfa = self.mind.local[robot]
        return dfa.step(q, event) not in dfa.rejecting

    def decide(self, outcome: Outcome, reason: str) -> None:
        if self.state.outcome == "running":
            self.state = replace(self.state, outcome=outcome, reason=reason, decided_tick=self.tick)

    # -- the step -------------------------------------------------------------------------------
    def run(self) -> StepResult[TeamState]:
        mind, me, q = self.mind, self.me, self.q
        deal = self.state.deal
        if deal is not None and deal.event in self.obs.served:
            deal = None  # served jointly: the agreement is fulfilled
        self.deal = maintain(self, deal)
        excluded = self.excluded(me)
        if q in mind.dfa.accepting:
            self.decide("satisfied", "local task satisfied: " + _word(self.state.word))
        elif not math.isfinite(mind.dist(me, excluded)[q]):
            self.decide("unsatisfiable", self.why_unsatisfiable(excluded))
        # Getting past other robots is the traffic rule's (minds.traffic), around every mind.
        move = self.act(excluded)
        done = self.state.outcome != "running" and not self.waiting_for()
        self.state = replace(
            self.state,
            deal=self.deal,
            neighbours=tuple(sorted(self.near)),
            gossip=self.gossip(),
            last_action=move.action,
        )
        cmd = Cmd(tick=self.tick, robot=me, action=move.action, serve=move.serve, done=done)
        share = Share(
            tick=self.tick,
            robot=me,
            cells=self.shared_cells(),
            served=self.state.word,
            proposals=tuple(self.records()),
        )
        status = Status(
            tick=self.tick,
            robot=me,
            dfa_state=q,
            verdict=verdict_in(q, mind.dfa.accepting, mind.dfa.rejecting),
            outcome=self.state.outcome,
            mode=move.mode,
            plan=capped(move.plan),
            frontier=move.frontier,
            reason=self.state.reason if self.state.outcome != "running" else move.reason,
        )
        return self.state, cmd, share, status

    def why_unsatisfiable(self, excluded: frozenset[str]) -> str:
        mind, q = self.mind, self.q
        lost = {e for e in mind.dfa.events if set(mind.owners[e]) & self.failed}
        if lost and math.isfinite(mind.dist(self.me, excluded - lost)[q]):
            who = sorted({j for e in lost for j in mind.owners[e] if j in self.failed})
            events = ", ".join(sorted(lost))
            return (
                f"unsatisfiable: robot {', '.join(map(str, who))} failed and the local task "
                f"needs {events}, which cannot be served without it"
            )
        missing = sorted(e for e in excluded if e not in lost)
        if missing:
            return (
                "unsatisfiable in this world: the explored map holds no reachable request of "
                f"{', '.join(missing)}"
            )
        return "unsatisfiable: no sequence of this robot's services completes its part"

    # -- choosing the move ----------------------------------------------------------------------
    def act(self, excluded: frozenset[str]) -> Move:
        """This tick's move: join or start an agreement, follow one, work, or wait."""
        deal = self.deal
        if deal is None:
            deal, why = respond(self)
            if deal is None:
                deal, why = propose(self)
            if deal is not None:
                self.deal = deal
                return stay(self.cell, "plan", why)
        if deal is not None:
            return follow(self, deal)
        if self.state.outcome == "running":
            return self.work(excluded)
        waiting = self.waiting_for()
        if waiting:
            return self.rally(waiting, f"helping: waiting for robots {waiting}")
        return self.rally((), "done: every partner is decided")

    def work(self, excluded: frozenset[str]) -> Move:
        """Serve the nearest solo request that makes progress, else gather the partners of a
        joint one, else explore the nearest frontier; with none of them, unsatisfiable."""
        mind, me, q = self.mind, self.me, self.q
        events = [e for e in mind.dfa.events if self.progress(me, q, e, excluded)]
        reach = self.field(self.cell)
        solo = []
        for e in events:
            if mind.owners[e] == (me,):
                for cell in self.requests.get(e, ()):
                    d = reach.reach(cell)
                    if d is not None:
                        solo.append((d, e, cell))
        if solo:
            d, e, cell = min(solo)
            if d == 0:
                why = f"serving {e} at {list(cell)}"
                return Move(action="serve", serve=(e,), mode="plan", plan=(self.cell,), reason=why)
            return Move.along(reach.path_to(cell), "plan", f"going to serve {e}")
        joint = [
            e
            for e in events
            if len(mind.owners[e]) > 1
            and any(reach.reach(c) is not None for c in self.requests.get(e, ()))
        ]
        if joint:

            def ready(e: str) -> bool:
                return all(j in self.heard for j in mind.owners[e] if j != me)

            e = min(joint, key=lambda e: (not ready(e), len(mind.owners[e]), e))
            others = tuple(j for j in mind.owners[e] if j != me)
            return self.rally(others, f"needs robots {list(others)} for {e}")
        explore = self.explore()
        if explore is not None:
            return explore
        self.decide("unsatisfiable", self.why_unsatisfiable(excluded | set(events)))
        return stay(self.cell, "idle", self.state.reason)

    def explore(self) -> Move | None:
        """To the nearest frontier cell through known free cells; None without one."""
        if not self.frontier.any():
            return None
        known = self.field(self.cell, known_only=True)
        options = [
            (d, r, c)
            for r, c in np.argwhere(self.frontier).tolist()
            if (d := known.reach((r, c))) is not None
        ]
        if not options:
            return None
        d, r, c = min(options)
        reason = f"exploring: frontier {[r, c]} at {d} moves"
        return Move.along(known.path_to((r, c)), "frontier", reason, frontier=(r, c))

    def waiting_for(self) -> list[int]:
        """Partners not known to be decided (nor failed): they may still need this robot."""
        out = []
        table = self.merged_gossip()
        for j in self.mind.partners:
            if j in self.failed:
                continue
            h = self.heard.get(j)
            entry = table.get(j)
            outcome = h.outcome if h is not None else "running" if entry is None else entry[2]
            if outcome == "running":
                out.append(j)
        return out

    def rally(self, others: tuple[int, ...] | list[int], why: str) -> Move:
        """Wait for ``others`` where the team meets: the start cell of the lowest live robot
        of this robot's group (team_nav.rally)."""
        live = [i for i in self.mind.group if i not in self.failed]
        target = self.mind.homes[min(live)] if live else self.cell
        met = bool(others) and all(j in self.heard for j in others)
        route = lambda cell: self.field(self.cell).path_to(cell)  # noqa: E731 - lazy: often unused
        return rally(self.cell, target, self.mind.zone, met, route, why)

    # -- what the robot tells its neighbours ----------------------------------------------------
    def merged_gossip(self) -> dict[int, Gossip]:
        table = dict(self.state.gossip)
        for h in self.heard.values():
            for key, entry in team_record(h.share).get("robots", {}).items():
                j = int(key)
                if j == self.me:
                    continue
                t = int(entry[0])
                if j not in table or t > table[j][0]:
                    table[j] = (t, int(entry[1]), str(entry[2]), (int(entry[3]), int(entry[4])))
        return table

    def gossip(self) -> Mapping[int, Gossip]:
        table = self.merged_gossip()
        table[self.me] = (self.tick, self.q, self.state.outcome, self.cell)
        return MappingProxyType(dict(sorted(table.items())))

    def records(self) -> list[dict[str, Any]]:
        robots = {
            str(j): [t, q, outcome, cell[0], cell[1]]
            for j, (t, q, outcome, cell) in self.state.gossip.items()
        }
        team = {
            "kind": "team",
            "heard": sorted(self.heard),
            "busy": None if self.deal is None else self.deal.id,
            "robots": robots,
        }
        return [team, *deal_records(self.me, self.deal), *self.notes]

    def shared_cells(self) -> tuple[Reading, ...]:
        """Everything known for a robot that just came into range, else what changed.

        Called after ``run`` stored this tick's neighbours in the state, so the first branch
        never fires today (every robot sends what changed); kept as the runs have it, since
        fixing it changes every team run's shares (reported in issue 13's work).
        """
        new, old = self.knowledge, self.old_knowledge
        if set(self.near) - set(self.state.neighbours) - {self.me}:
            mask = new.known
        else:
            relabelled = (new.labels != old.labels).astype(bool)
            mask = ((new.known != old.known) | (new.free != old.free) | relabelled) & new.known
        return tuple(
            Reading(cell=(r, c), free=bool(new.free[r, c]), labels=tuple(sorted(new.labels[r, c])))
            for r, c in np.argwhere(mask).tolist()
        )


def _requests(knowledge: Knowledge) -> dict[str, list[Cell]]:
    """Request type -> known request cells (row-major): the labels of known free cells."""
    out: dict[str, list[Cell]] = {}
    labels = knowledge.labels
    for r, c in np.argwhere(knowledge.free).tolist():
        for e in labels[r, c]:
            out.setdefault(e, []).append((r, c))
    return out


def _word(word: tuple[str, ...]) -> str:
    return " ".join(word) if word else "the empty word"
