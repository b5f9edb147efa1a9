"""A team robot's pure step (chapter 4, teams): its part P_i(L(φ)), serving, joint service.

``step(mind, state, obs, inbox) -> (state, cmd, share, status)`` like ``agents.mind.step``; the
rules (docs/teams.md) in short:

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
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from tlswarm.agents.logic.traces import Distribution, EventDFA, distribute
from tlswarm.agents.minds.team_nav import Field, action_along, flood, optimistic, sidestep
from tlswarm.agents.planning.explore import Knowledge
from tlswarm.core.grid import MOVES, Cell
from tlswarm.wire.messages import Cmd, Obs, Reading, Share, Status

# Handshake: proposed at k, accepted at k+1, confirmed at k+2, seen confirmed at k+3; everyone
# stands still until then, so whoever was in range at k+1 still is (positions do not change).
CONFIRM_AFTER = 2
ACCEPT_TIMEOUT = 4
DEADLINE_SLACK = 12  # ticks beyond 3 x the longest estimated approach before a deal expires


def agent_name(robot: int) -> str:
    """The agent name of a team robot in the distributed alphabet (an identifier)."""
    return f"r{robot}"


@dataclass(frozen=True, eq=False)
class TeamMind:
    """What a team robot is given at launch: its id, every team robot's local DFA and homes."""

    robot: int
    task: str
    team: tuple[int, ...]
    owners: Mapping[str, tuple[int, ...]]
    local: Mapping[int, EventDFA]
    homes: Mapping[int, Cell]
    partners: tuple[int, ...]
    group: tuple[int, ...]  # robots connected to this one by shared events, itself included
    zone: float  # rally zone radius: half the smallest comm_range, so robots in it hear each other
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    @staticmethod
    def build(scenario: Any, robot: int, distribution: Distribution | None = None) -> TeamMind:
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
        return TeamMind(
            robot=robot,
            task=scenario.team_task,
            team=tuple(team),
            owners=MappingProxyType(owners),
            local=MappingProxyType({i: dist.local[agent_name(i)] for i in team}),
            homes=MappingProxyType({i: tuple(scenario.robots[i].start) for i in team}),
            partners=tuple(partners),
            group=tuple(sorted(group)),
            zone=min(ranges) / 2.0,
        )

    @property
    def dfa(self) -> EventDFA:
        return self.local[self.robot]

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


def team_distribution(scenario: Any) -> Distribution:
    """The scenario's team task distributed over its team robots' services (or refused)."""
    alphabets = {agent_name(i): scenario.robots[i].services for i in scenario.team()}
    return distribute(scenario.team_task, alphabets, propositions=scenario.propositions())


@dataclass(frozen=True, kw_only=True)
class Deal:
    """A joint service agreement: who serves ``event`` at ``cell`` by ``deadline``.

    ``phase``: "proposed" (the leader, awaiting accepts), "accepted" (a member, awaiting the
    leader's confirmation), "agreed" (everyone goes to ``cell``). ``since`` is the tick the
    phase began.
    """

    id: str
    event: str
    cell: Cell
    members: tuple[int, ...]
    deadline: int
    phase: str
    since: int

    @property
    def leader(self) -> int:
        return self.members[0]

    def record(self) -> dict[str, Any]:
        return {
            "kind": "propose",
            "id": self.id,
            "event": self.event,
            "cell": list(self.cell),
            "members": list(self.members),
            "deadline": self.deadline,
            "phase": self.phase,
        }


@dataclass(frozen=True, eq=False)
class TeamState:
    """What a team robot has learnt. ``q`` is None before the first observation."""

    knowledge: Knowledge
    cell: Cell | None = None
    q: int | None = None
    word: tuple[str, ...] = ()
    outcome: str = "running"
    reason: str = ""
    decided_tick: int | None = None
    # robot -> (tick, local DFA state, outcome, cell): the newest heard, directly or relayed
    gossip: Mapping[int, tuple[int, int, str, Cell]] = field(
        default_factory=lambda: MappingProxyType({})
    )
    neighbours: tuple[int, ...] = ()
    deal: Deal | None = None
    blocked: int = 0
    yielding: int = 0
    last_action: str = "stay"


def initial_team_state(knowledge: Knowledge) -> TeamState:
    return TeamState(knowledge=knowledge)


@dataclass(frozen=True)
class _Heard:
    """One neighbour's share as the step reads it: its team record and protocol records."""

    robot: int
    share: Share
    busy: str | None
    q: int | None
    outcome: str
    cell: Cell | None
    records: tuple[dict, ...]

    @staticmethod
    def of(share: Share) -> _Heard:
        team = next((p for p in share.proposals if p.get("kind") == "team"), {})
        own = team.get("robots", {}).get(str(share.robot))
        return _Heard(
            robot=share.robot,
            share=share,
            busy=team.get("busy"),
            q=None if own is None else int(own[1]),
            outcome="running" if own is None else str(own[2]),
            cell=None if own is None else (int(own[3]), int(own[4])),
            records=tuple(p for p in share.proposals if p.get("kind") != "team"),
        )

    def find(self, kind: str, deal_id: str) -> dict | None:
        return next(
            (p for p in self.records if p.get("kind") == kind and p.get("id") == deal_id), None
        )


def step(
    mind: TeamMind, state: TeamState, obs: Obs, inbox: tuple[Share, ...]
) -> tuple[TeamState, Cmd, Share, Status]:
    """One tick of a team robot; pure (the same inputs give the same outputs)."""
    return _Tick(mind, state, obs, inbox).run()


class _Tick:
    """The working values of one step (a function split into parts, not an object with a life)."""

    def __init__(self, mind: TeamMind, state: TeamState, obs: Obs, inbox: tuple[Share, ...]):
        self.mind, self.obs, self.tick = mind, obs, obs.tick
        self.me = mind.robot
        near = set(obs.neighbours)
        # Range gating: only shares of listed neighbours, of the previous tick, count.
        shares = sorted(
            (s for s in inbox if s.robot in near and s.robot != self.me and s.tick == obs.tick - 1),
            key=lambda s: s.robot,
        )
        self.heard = {s.robot: _Heard.of(s) for s in shares}
        self.near = near
        self.failed = frozenset(obs.failed)
        # Heard cells first (robot-id order), own readings last: the freshest source wins.
        readings = [r for s in shares for r in s.cells]
        readings.extend(obs.readings)
        knowledge = state.knowledge.update(readings) if readings else state.knowledge
        self.old_knowledge = state.knowledge
        self.knowledge = knowledge
        self.cell: Cell = (int(obs.cell[0]), int(obs.cell[1]))
        dfa = mind.dfa
        q = dfa.initial if state.q is None else state.q
        word = state.word
        for e in obs.served:
            if e in dfa.events:
                q = dfa.step(q, e)
                word = (*word, e)
        moved = state.cell is not None and self.cell != state.cell
        self.blocked = state.blocked + 1 if state.last_action in MOVES and not moved else 0
        self.state = replace(state, knowledge=knowledge, cell=self.cell, q=q, word=word)
        self.notes: list[dict] = []
        self.requests = _requests(knowledge)
        self.frontier = knowledge.frontier_mask()
        self._fields: dict[tuple[Cell, bool], Field] = {}

    # -- small helpers ------------------------------------------------------------------------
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

    def decide(self, outcome: str, reason: str) -> None:
        if self.state.outcome == "running":
            self.state = replace(self.state, outcome=outcome, reason=reason, decided_tick=self.tick)

    # -- the step -----------------------------------------------------------------------------
    def run(self) -> tuple[TeamState, Cmd, Share, Status]:
        mind, me = self.mind, self.me
        deal = self.state.deal
        if deal is not None and deal.event in self.obs.served:
            deal = None  # served jointly: the agreement is fulfilled
        self.deal = self.maintain(deal)
        q = self.state.q
        excluded = self.excluded(me)
        d = mind.dist(me, excluded)
        if q in mind.dfa.accepting:
            self.decide("satisfied", "local task satisfied: " + _word(self.state.word))
        elif not math.isfinite(d[q]):
            self.decide("unsatisfiable", self.why_unsatisfiable(excluded))
        action, serve, mode, plan, frontier, reason = self.act(excluded)
        yielding = max(0, self.state.yielding - 1)
        if action in MOVES and self.state.yielding > 0:
            action, reason = "stay", reason + "; giving way"
        elif action in MOVES and self.blocked >= 2:
            # Two bodies pushing head-on both stay put: the higher id steps aside and holds
            # for two ticks, the lower id waits one tick, then goes on.
            close = [
                j for j, h in self.heard.items() if h.cell and math.dist(h.cell, self.cell) < 1.5
            ]
            if any(j < me for j in close):
                nxt = plan[1] if len(plan) > 1 else None
                action = sidestep(self.knowledge, self.cell, nxt, me + self.tick)
                yielding = 2
                reason += f"; blocked {self.blocked} ticks, stepping aside {action}"
            else:
                action, reason = "stay", reason + f"; blocked {self.blocked} ticks, waiting"
        waiting = self.waiting_for()
        done = self.state.outcome != "running" and not waiting
        self.state = replace(
            self.state,
            deal=self.deal,
            neighbours=tuple(sorted(self.near)),
            gossip=self.gossip(),
            blocked=self.blocked,
            yielding=yielding,
            last_action=action,
        )
        cmd = Cmd(tick=self.tick, robot=me, action=action, serve=serve, done=done)
        share = Share(
            tick=self.tick,
            robot=me,
            cells=self.shared_cells(),
            served=self.state.word,
            proposals=tuple(self.records()),
        )
        dfa = mind.dfa
        verdict = "good" if q in dfa.accepting else "bad" if q in dfa.rejecting else "inconclusive"
        status = Status(
            tick=self.tick,
            robot=me,
            dfa_state=q,
            verdict=verdict,
            outcome=self.state.outcome,
            mode=mode,
            plan=tuple(plan),
            frontier=frontier,
            reason=self.state.reason if self.state.outcome != "running" else reason,
        )
        return self.state, cmd, share, status

    def why_unsatisfiable(self, excluded: frozenset[str]) -> str:
        mind, q = self.mind, self.state.q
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

    # -- the joint-service protocol -----------------------------------------------------------
    def maintain(self, deal: Deal | None) -> Deal | None:
        """The agreement after this tick's news: confirmed, kept, or cancelled (with a note)."""
        if deal is None:
            return None
        gone = [j for j in deal.members if j in self.failed]
        if gone:
            return self.cancel(deal, f"robot {gone[0]} failed")
        others = [j for j in deal.members if j != self.me]
        if deal.phase == "proposed":
            missing = [j for j in others if j not in self.heard]
            if missing:
                return self.cancel(deal, f"robot {missing[0]} left range")
            if self.tick - deal.since < CONFIRM_AFTER:
                return deal
            for j in others:
                if self.heard[j].find("accept", deal.id) is None:
                    return self.cancel(deal, f"robot {j} did not accept")
            return replace(deal, phase="agreed", since=self.tick)
        if deal.phase == "accepted":
            leader = self.heard.get(deal.leader)
            if leader is None:
                return self.cancel(deal, f"leader {deal.leader} left range")
            rec = leader.find("propose", deal.id)
            if rec is None:
                return self.cancel(deal, f"leader {deal.leader} cancelled")
            if rec.get("phase") == "agreed":
                return replace(deal, phase="agreed", since=self.tick)
            if self.tick - deal.since > ACCEPT_TIMEOUT:
                return self.cancel(deal, "no confirmation")
            return deal
        if self.tick >= deal.deadline:
            return self.cancel(deal, f"deadline {deal.deadline} passed")
        for j in others:
            h = self.heard.get(j)
            if h is not None and h.busy != deal.id and self.tick - deal.since > 1:
                return self.cancel(deal, f"robot {j} left the agreement")
        return deal

    def cancel(self, deal: Deal, why: str) -> None:
        self.notes.append({"kind": "cancel", "id": deal.id, "reason": why})
        return None

    def respond(self) -> tuple[Deal | None, str]:
        """Accept the first acceptable proposal addressed to this robot (lowest leader)."""
        q = self.state.q
        for j in sorted(self.heard):
            for rec in self.heard[j].records:
                if rec.get("kind") != "propose" or rec.get("phase") != "proposed":
                    continue
                members = tuple(int(x) for x in rec.get("members", ()))
                if self.me not in members or members[0] != j:
                    continue
                event, cell = str(rec["event"]), (int(rec["cell"][0]), int(rec["cell"][1]))
                ok = (
                    self.deal is None
                    and event in self.mind.dfa.events
                    and self.harmless(self.me, q, event)
                    and self.field(self.cell).reach(cell) is not None
                )
                if not ok:
                    self.notes.append({"kind": "decline", "id": rec["id"]})
                    continue
                self.deal = Deal(
                    id=str(rec["id"]),
                    event=event,
                    cell=cell,
                    members=members,
                    deadline=int(rec["deadline"]),
                    phase="accepted",
                    since=self.tick,
                )
                return self.deal, f"accepted {event} at {list(cell)} from robot {j}"
        return None, ""

    def propose(self) -> tuple[Deal | None, str]:
        """As leader of a joint event, propose it when every owner is in range and free, it
        harms none and helps one of them; the request cell is the one nearest to all."""
        mind, me = self.mind, self.me
        best = None
        for event in mind.dfa.events:
            members = mind.owners[event]
            if len(members) < 2 or members[0] != me or set(members) & self.failed:
                continue
            others = [self.heard.get(j) for j in members if j != me]
            if any(
                h is None or h.busy is not None or h.q is None or h.cell is None for h in others
            ):
                continue
            states = {me: self.state.q} | {h.robot: h.q for h in others}
            if not all(self.harmless(j, states[j], event) for j in members):
                continue
            if not any(self.progress(j, states[j], event, self.excluded(j)) for j in members):
                continue
            cells = {me: self.cell} | {h.robot: h.cell for h in others}
            for cell in self.requests.get(event, ()):
                dists = [self.field(cells[j]).reach(cell) for j in members]
                if any(x is None for x in dists):
                    continue
                key = (max(dists), sum(dists), event, cell)
                if best is None or key < best[0]:
                    best = (key, event, cell, members)
        if best is None:
            return None, ""
        (longest, _, _, _), event, cell, members = best
        deal = Deal(
            id=f"{me}-{self.tick}",
            event=event,
            cell=cell,
            members=members,
            deadline=self.tick + CONFIRM_AFTER + 2 + 3 * longest + DEADLINE_SLACK,
            phase="proposed",
            since=self.tick,
        )
        return deal, f"proposed {event} at {list(cell)} to robots {list(members[1:])}"

    # -- choosing the action ------------------------------------------------------------------
    def act(self, excluded: frozenset[str]):
        """(action, serve, mode, plan, frontier, reason) for this tick."""
        here = [self.cell]
        deal = self.deal
        if deal is None:
            deal, why = self.respond()
            if deal is None:
                deal, why = self.propose()
            if deal is not None:
                self.deal = deal
                return "stay", (), "plan", here, None, why
        if deal is not None:
            return self.follow(deal)
        if self.state.outcome == "running":
            return self.work(excluded)
        waiting = self.waiting_for()
        if waiting:
            return self.rally(waiting, f"helping: waiting for robots {waiting}")
        return self.rally((), "done: every partner is decided")

    def follow(self, deal: Deal):
        here = [self.cell]
        what = f"{deal.event} at {list(deal.cell)} with robots {list(deal.members)}"
        if deal.phase != "agreed" or (deal.leader == self.me and deal.since == self.tick):
            return "stay", (), "plan", here, None, f"agreeing on {what} ({deal.phase})"
        if self.cell != deal.cell:
            path = self.field(self.cell).path_to(deal.cell)
            return action_along(path), (), "plan", path, None, f"going to serve {what}"
        present = [
            j
            for j in deal.members
            if j != self.me
            and (h := self.heard.get(j)) is not None
            and h.cell == deal.cell
            and h.busy == deal.id
        ]
        if len(present) == len(deal.members) - 1:
            return "serve", (deal.event,), "plan", here, None, f"serving {what}"
        return "stay", (), "plan", here, None, f"waiting at the meeting cell for {what}"

    def work(self, excluded: frozenset[str]):
        mind, me, q = self.mind, self.me, self.state.q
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
                return "serve", (e,), "plan", [self.cell], None, f"serving {e} at {list(cell)}"
            path = reach.path_to(cell)
            return action_along(path), (), "plan", path, None, f"going to serve {e}"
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
        frontier = self.frontier
        if frontier.any():
            known = self.field(self.cell, known_only=True)
            options = [
                (d, r, c)
                for r, c in np.argwhere(frontier).tolist()
                if (d := known.reach((r, c))) is not None
            ]
            if options:
                d, r, c = min(options)
                path = known.path_to((r, c))
                reason = f"exploring: frontier {[r, c]} at {d} moves"
                return action_along(path), (), "frontier", path, (r, c), reason
        self.decide("unsatisfiable", self.why_unsatisfiable(excluded | set(events)))
        return "stay", (), "idle", [self.cell], None, self.state.reason

    def waiting_for(self) -> list[int]:
        """Partners not known to be decided (nor failed): they may still need this robot."""
        out = []
        for j in self.mind.partners:
            if j in self.failed:
                continue
            h = self.heard.get(j)
            entry = self.merged_gossip().get(j)
            outcome = h.outcome if h is not None else "running" if entry is None else entry[2]
            if outcome == "running":
                out.append(j)
        return out

    def rally(self, others: tuple[int, ...] | list[int], why: str):
        """Wait where the team meets: stay once every robot waited for is in range (or, with
        nobody to wait for, inside the rally zone); else walk to the rally cell."""
        here = [self.cell]
        live = [i for i in self.mind.group if i not in self.failed]
        target = self.mind.homes[min(live)] if live else self.cell
        if others and all(j in self.heard for j in others):
            return "stay", (), "idle", here, None, f"{why}: in range, waiting"
        if math.dist(self.cell, target) <= self.mind.zone:
            return "stay", (), "idle", here, None, f"{why}: at the rally cell {list(target)}"
        path = self.field(self.cell).path_to(target)
        if not path:
            return "stay", (), "idle", here, None, f"{why}: the rally cell is unreachable"
        return action_along(path), (), "plan", path, None, f"{why}: to the rally cell"

    # -- what the robot tells its neighbours --------------------------------------------------
    def merged_gossip(self) -> dict[int, tuple]:
        table = dict(self.state.gossip)
        for h in self.heard.values():
            team = next((p for p in h.share.proposals if p.get("kind") == "team"), {})
            for key, entry in team.get("robots", {}).items():
                j = int(key)
                if j == self.me:
                    continue
                t = int(entry[0])
                if j not in table or t > table[j][0]:
                    table[j] = (t, int(entry[1]), str(entry[2]), (int(entry[3]), int(entry[4])))
        return table

    def gossip(self) -> Mapping[int, tuple]:
        table = self.merged_gossip()
        table[self.me] = (self.tick, self.state.q, self.state.outcome, self.cell)
        return MappingProxyType(dict(sorted(table.items())))

    def records(self) -> list[dict]:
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
        out = [team]
        if self.deal is not None:
            if self.deal.leader == self.me:
                out.append(self.deal.record())
            else:
                out.append({"kind": "accept", "id": self.deal.id, "event": self.deal.event})
        return out + self.notes

    def shared_cells(self) -> tuple[Reading, ...]:
        """Everything known for a robot that just came into range, else what changed."""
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


@dataclass(frozen=True, eq=False)
class Agent:
    """A robot's planner as the process (and replay) runs it."""

    mind: Any
    state: Any
    step: Callable[[Any, Any, Obs, tuple[Share, ...]], tuple[Any, Cmd, Share, Status]]


def agent_for(scenario: Any, robot: int, distribution: Distribution | None = None) -> Agent:
    """The team mind for a robot without its own task when [task] formula is set, else the
    single-robot mind of its task."""
    from tlswarm.agents.minds import single

    if getattr(scenario, "dice", None) is not None:
        # DICE (docs/dice.md): the robot executes the policy synthesised for the CSL formula.
        from tlswarm.agents.minds import dice as dice_robot

        mind = dice_robot.DiceMind.build(scenario, robot)
        return Agent(mind=mind, state=dice_robot.DiceState(), step=dice_robot.step)
    start = single.initial_state(scenario.grid.shape, scenario.belief, scenario.known)
    spec = scenario.robots[robot]
    # One robot under [task] formula is not a team: with noise it is the chapter-5 robot.
    alone = len(scenario.robots) == 1
    if spec.task is None and scenario.team_task is not None and not (alone and _noisy(scenario)):
        team_mind = TeamMind.build(scenario, robot, distribution)
        return Agent(mind=team_mind, state=initial_team_state(start.knowledge), step=step)
    task = scenario.task_of(robot)
    if _noisy(scenario):
        # Chapter 5: noisy sensing, slip or uncertain regions -> the MOMDP robot.
        from tlswarm.agents.minds import noisy

        mind = noisy.NoisyMind.for_scenario(scenario, robot)
        state = noisy.initial_state(mind, scenario.grid.shape, scenario.belief, scenario.known)
        return Agent(mind=mind, state=state, step=noisy.step)
    return Agent(mind=single.Mind.for_task(robot, task), state=start, step=single.step)


def _noisy(scenario: Any) -> bool:
    return bool(
        scenario.uncertain
        or scenario.sensing.false_positive
        or scenario.sensing.false_negative
        or scenario.motion.slip
    )
