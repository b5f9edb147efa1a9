"""The team robots' joint-service protocol: propose -> accept -> agreed, Deal records, meeting."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Protocol

from tlswarm.agents.minds.team_nav import Field, Move, stay
from tlswarm.core.grid import Cell
from tlswarm.wire.messages import Share

# Handshake: proposed at k, accepted at k+1, confirmed at k+2, seen confirmed at k+3; everyone
# stands still until then, so whoever was in range at k+1 still is (positions do not change).
CONFIRM_AFTER = 2
ACCEPT_TIMEOUT = 4
DEADLINE_SLACK = 12  # ticks beyond 3 x the longest estimated approach before a deal expires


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


@dataclass(frozen=True)
class Heard:
    """One neighbour's share as the step reads it: its team record and protocol records."""

    robot: int
    share: Share
    busy: str | None
    q: int | None
    outcome: str
    cell: Cell | None
    records: tuple[dict[str, Any], ...]

    @staticmethod
    def of(share: Share) -> Heard:
        team = team_record(share)
        own = team.get("robots", {}).get(str(share.robot))
        return Heard(
            robot=share.robot,
            share=share,
            busy=team.get("busy"),
            q=None if own is None else int(own[1]),
            outcome="running" if own is None else str(own[2]),
            cell=None if own is None else (int(own[3]), int(own[4])),
            records=tuple(p for p in share.proposals if p.get("kind") != "team"),
        )

    def find(self, kind: str, deal_id: str) -> dict[str, Any] | None:
        return next(
            (p for p in self.records if p.get("kind") == kind and p.get("id") == deal_id), None
        )


def team_record(share: Share) -> dict[str, Any]:
    """The share's team record (heard, busy, the gossip table); {} when it has none."""
    return next((p for p in share.proposals if p.get("kind") == "team"), {})


class Tick(Protocol):
    """What the protocol reads of one team robot's tick (``team._Tick`` is one)."""

    me: int
    tick: int
    cell: Cell
    q: int
    heard: Mapping[int, Heard]
    failed: frozenset[int]
    requests: Mapping[str, list[Cell]]
    notes: list[dict[str, Any]]

    @property
    def events(self) -> tuple[str, ...]: ...

    @property
    def owners(self) -> Mapping[str, tuple[int, ...]]: ...

    def field(self, source: Cell, known_only: bool = False) -> Field: ...

    def excluded(self, robot: int) -> frozenset[str]: ...

    def progress(self, robot: int, q: int, event: str, excluded: frozenset[str]) -> bool: ...

    def harmless(self, robot: int, q: int, event: str) -> bool: ...


def maintain(t: Tick, deal: Deal | None) -> Deal | None:
    """The agreement after this tick's news: confirmed, kept, or cancelled (with a note)."""
    if deal is None:
        return None
    gone = [j for j in deal.members if j in t.failed]
    if gone:
        return cancel(t, deal, f"robot {gone[0]} failed")
    others = [j for j in deal.members if j != t.me]
    if deal.phase == "proposed":
        missing = [j for j in others if j not in t.heard]
        if missing:
            return cancel(t, deal, f"robot {missing[0]} left range")
        if t.tick - deal.since < CONFIRM_AFTER:
            return deal
        for j in others:
            if t.heard[j].find("accept", deal.id) is None:
                return cancel(t, deal, f"robot {j} did not accept")
        return replace(deal, phase="agreed", since=t.tick)
    if deal.phase == "accepted":
        leader = t.heard.get(deal.leader)
        if leader is None:
            return cancel(t, deal, f"leader {deal.leader} left range")
        rec = leader.find("propose", deal.id)
        if rec is None:
            return cancel(t, deal, f"leader {deal.leader} cancelled")
        if rec.get("phase") == "agreed":
            return replace(deal, phase="agreed", since=t.tick)
        if t.tick - deal.since > ACCEPT_TIMEOUT:
            return cancel(t, deal, "no confirmation")
        return deal
    if t.tick >= deal.deadline:
        return cancel(t, deal, f"deadline {deal.deadline} passed")
    for j in others:
        h = t.heard.get(j)
        if h is not None and h.busy != deal.id and t.tick - deal.since > 1:
            return cancel(t, deal, f"robot {j} left the agreement")
    return deal


def cancel(t: Tick, deal: Deal, why: str) -> Deal | None:
    """No agreement any more (None): a cancel note for the partners says which and why."""
    t.notes.append({"kind": "cancel", "id": deal.id, "reason": why})
    return None


def respond(t: Tick) -> tuple[Deal | None, str]:
    """Accept the first acceptable proposal addressed to this robot (lowest leader); decline
    the others it saw first. Called only by a robot without an agreement."""
    for j in sorted(t.heard):
        for rec in t.heard[j].records:
            if rec.get("kind") != "propose" or rec.get("phase") != "proposed":
                continue
            members = tuple(int(x) for x in rec.get("members", ()))
            if t.me not in members or members[0] != j:
                continue
            event, cell = str(rec["event"]), (int(rec["cell"][0]), int(rec["cell"][1]))
            ok = (
                event in t.events
                and t.harmless(t.me, t.q, event)
                and t.field(t.cell).reach(cell) is not None
            )
            if not ok:
                t.notes.append({"kind": "decline", "id": rec["id"]})
                continue
            deal = Deal(
                id=str(rec["id"]),
                event=event,
                cell=cell,
                members=members,
                deadline=int(rec["deadline"]),
                phase="accepted",
                since=t.tick,
            )
            return deal, f"accepted {event} at {list(cell)} from robot {j}"
    return None, ""


def propose(t: Tick) -> tuple[Deal | None, str]:
    """As leader of a joint event, propose it when every owner is in range and free, it
    harms none and helps one of them; the request cell is the one nearest to all."""
    me = t.me
    best = None
    for event in t.events:
        members = t.owners[event]
        if len(members) < 2 or members[0] != me or set(members) & t.failed:
            continue
        others = [t.heard.get(j) for j in members if j != me]
        if any(h is None or h.busy is not None or h.q is None or h.cell is None for h in others):
            continue
        states = {me: t.q} | {h.robot: h.q for h in others if h is not None and h.q is not None}
        if not all(t.harmless(j, states[j], event) for j in members):
            continue
        if not any(t.progress(j, states[j], event, t.excluded(j)) for j in members):
            continue
        cells = {me: t.cell} | {
            h.robot: h.cell for h in others if h is not None and h.cell is not None
        }
        for cell in t.requests.get(event, ()):
            dists = [t.field(cells[j]).reach(cell) for j in members]
            if any(x is None for x in dists):
                continue
            known = [x for x in dists if x is not None]
            key = (max(known), sum(known), event, cell)
            if best is None or key < best[0]:
                best = (key, event, cell, members)
    if best is None:
        return None, ""
    (longest, _, _, _), event, cell, members = best
    deal = Deal(
        id=f"{me}-{t.tick}",
        event=event,
        cell=cell,
        members=members,
        deadline=t.tick + CONFIRM_AFTER + 2 + 3 * longest + DEADLINE_SLACK,
        phase="proposed",
        since=t.tick,
    )
    return deal, f"proposed {event} at {list(cell)} to robots {list(members[1:])}"


def follow(t: Tick, deal: Deal) -> Move:
    """What an agreement asks of this robot now: wait for it to be agreed, go to the meeting
    cell, wait there for the partners, or serve once every member is present."""
    what = f"{deal.event} at {list(deal.cell)} with robots {list(deal.members)}"
    if deal.phase != "agreed" or (deal.leader == t.me and deal.since == t.tick):
        return stay(t.cell, "plan", f"agreeing on {what} ({deal.phase})")
    if t.cell != deal.cell:
        path = t.field(t.cell).path_to(deal.cell)
        return Move.along(path, "plan", f"going to serve {what}")
    present = [
        j
        for j in deal.members
        if j != t.me
        and (h := t.heard.get(j)) is not None
        and h.cell == deal.cell
        and h.busy == deal.id
    ]
    if len(present) == len(deal.members) - 1:
        return Move(
            action="serve",
            serve=(deal.event,),
            mode="plan",
            plan=(t.cell,),
            reason=f"serving {what}",
        )
    return stay(t.cell, "plan", f"waiting at the meeting cell for {what}")


def deal_records(me: int, deal: Deal | None) -> list[dict[str, Any]]:
    """What a robot tells of its agreement: the leader its proposal, a member its accept."""
    if deal is None:
        return []
    if deal.leader == me:
        return [deal.record()]
    return [{"kind": "accept", "id": deal.id, "event": deal.event}]
