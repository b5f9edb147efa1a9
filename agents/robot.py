"""The robot process: bus in (obs, neighbours' shares) -> mind.step -> bus out (cmd, share)."""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import zenoh

from tlswarm.agents.minds.base import Mind
from tlswarm.agents.minds.select import mind_for
from tlswarm.agents.planning.product import avoid_scipy
from tlswarm.agents.scenario import load_scenario
from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import exit_code
from tlswarm.core.scenario import Scenario
from tlswarm.wire import keys
from tlswarm.wire.codec import compile_fast, decode_fast, encode
from tlswarm.wire.lifeline import watch_parent
from tlswarm.wire.messages import Control, Event, Obs, Reading, Share
from tlswarm.wire.session import (
    Publisher,
    close_session,
    declare_cached_publisher,
    declare_publisher,
    declare_token,
    open_client,
    subscribe_with_history,
    watch_liveliness,
)

# How long a robot waits for a neighbour's share of the previous tick before going on without
# it. The share is published before the neighbour's cmd, and the sim listed the neighbour only
# because that cmd arrived, so a missing share means the neighbour died in between.
SHARE_WAIT_S = 5.0
# A neighbour's share arrives on the subscription (a new subscription's history brings the one
# published before it existed); after this long the robot asks the neighbour's queryable too.
SHARE_GRACE_S = 0.05
SHARE_KEEP = 4  # ticks of own shares kept for such queries
# Shares a new subscription fetches from the neighbour's cache: its newest is of tick k - 1 or,
# if it already answered obs k, of tick k (it cannot be further ahead: obs k + 1 waits for us).
SHARE_HISTORY = 2
# A robot follows (subscribes to) exactly the neighbours its obs lists, and lets a subscription
# go once that robot has been out of range this many ticks: a robot at the edge of the range
# then does not cost a declaration and a query every tick, while one that walked away stops
# costing a delivery and a decode every tick (issue 15: robots kept every robot they ever
# met and received ~7 shares a tick where they needed ~1).
FOLLOW_LINGER = 2

Inbox = queue.Queue[tuple[str, bytes]]
"""What the subscriptions hand the main loop: (kind, payload), kind "obs", "event", ..."""


@dataclass(frozen=True)
class RobotConfig:
    router: str
    run_id: str
    scenario: str
    robot: int
    seed: int | None = None
    max_ticks: int | None = None
    parent: int | None = None


class _Bus:
    """The robot's subscriptions: its obs, the run's event/control, and neighbours' shares."""

    def __init__(self, session: zenoh.Session, run_id: str, robot: int) -> None:
        self.session = session
        self.run_id = run_id
        self.robot = robot
        self.inbox: Inbox = queue.Queue()
        self.shares: dict[tuple[int, int], Share] = {}
        self.share_ready = threading.Condition()
        self.share_subs: dict[int, zenoh.ext.AdvancedSubscriber[None]] = {}
        self.last_listed: dict[int, int] = {}  # followed robot -> last tick its obs listed it
        self.sent: dict[int, bytes] = {}
        self.queryable = session.declare_queryable(
            keys.robot_key(run_id, robot, "share"), self._on_query
        )
        self.subs = [
            session.declare_subscriber(
                keys.robot_key(run_id, robot, "obs"),
                lambda s: self.inbox.put(("obs", bytes(s.payload.to_bytes()))),
            ),
            session.declare_subscriber(
                keys.event_key(run_id),
                lambda s: self.inbox.put(("event", bytes(s.payload.to_bytes()))),
            ),
            session.declare_subscriber(
                keys.control_key(run_id),
                lambda s: self.inbox.put(("control", bytes(s.payload.to_bytes()))),
            ),
        ]
        # No Clock subscription: the run's end also comes as the final Obs, the "end" Event, or
        # the sim's token going away, and a Clock sample per tick costs a delivery per robot.

    def follow(self, tick: int, neighbours: Sequence[int]) -> None:
        """Subscribe to the shares of robots that came into range; drop those long gone."""
        for j in neighbours:
            if j == self.robot:
                continue
            self.last_listed[j] = tick
            if j not in self.share_subs:
                # The share asked for next (tick - 1) was published before this subscription
                # existed; the history brings it from j's cache, answered by zenoh in j without
                # j's Python (a Python queryable there waits for j's GIL: ~5 ms a query).
                self.share_subs[j] = subscribe_with_history(
                    self.session,
                    keys.robot_key(self.run_id, j, "share"),
                    self._on_share,
                    keep=SHARE_HISTORY,
                )
        for j in [j for j, seen in self.last_listed.items() if seen < tick - FOLLOW_LINGER]:
            del self.last_listed[j]
            _quietly(self.share_subs.pop(j).undeclare)

    def _on_share(self, sample: zenoh.Sample) -> None:
        self._store(decode_fast(Share, bytes(sample.payload.to_bytes())))

    def _store(self, share: Share) -> None:
        with self.share_ready:
            self.shares[(share.tick, share.robot)] = share
            self.share_ready.notify_all()

    def publish_share(self, publisher: Publisher, share: Share) -> None:
        """Keep the share for late queries (newest few ticks), then publish it."""
        data = encode(share)
        with self.share_ready:
            self.sent[share.tick] = data
            for tick in [t for t in self.sent if t < share.tick - SHARE_KEEP]:
                del self.sent[tick]
        publisher.put_bytes(data)

    def _on_query(self, query: zenoh.Query) -> None:
        # A robot that just came into range missed our share on its (new) subscription:
        # answer from what we kept. Our share of tick k exists before our cmd of tick k, and
        # the asker only asks after the sim listed us, i.e. after our cmd arrived.
        tick = query.parameters.get("tick")
        with self.share_ready:
            data = self.sent.get(int(tick)) if tick is not None and tick.isdigit() else None
        if data is not None:
            query.reply(query.key_expr, data)

    def collect(self, tick: int, neighbours: Sequence[int]) -> tuple[Share, ...]:
        """Shares of ``tick`` from every listed neighbour: subscription first, query the rest."""
        deadline = time.monotonic() + SHARE_WAIT_S
        wanted = [(tick, j) for j in neighbours if j != self.robot]
        queried = False
        with self.share_ready:
            while True:
                missing = [k for k in wanted if k not in self.shares]
                left = deadline - time.monotonic()
                if not missing or left <= 0:
                    break
                if not queried and left < SHARE_WAIT_S - SHARE_GRACE_S:
                    queried = True
                    self.share_ready.release()
                    try:
                        self._query(missing)
                    finally:
                        self.share_ready.acquire()
                    continue
                self.share_ready.wait(min(left, SHARE_GRACE_S) if not queried else left)
            got = tuple(self.shares[k] for k in wanted if k in self.shares)
            for k in [k for k in self.shares if k[0] <= tick]:
                del self.shares[k]
        return got

    def _query(self, missing: list[tuple[int, int]]) -> None:
        pending = [
            self.session.get(
                f"{keys.robot_key(self.run_id, j, 'share')}?tick={tick}", timeout=SHARE_WAIT_S
            )
            for tick, j in missing
        ]
        for replies in pending:
            for reply in replies:
                if reply.ok is not None:
                    self._store(decode_fast(Share, bytes(reply.ok.payload.to_bytes())))

    def close(self) -> None:
        """Undeclare every subscription and the queryable (again: nothing happens)."""
        for sub in self.subs:
            _quietly(sub.undeclare)
        for share_sub in self.share_subs.values():
            _quietly(share_sub.undeclare)
        _quietly(self.queryable.undeclare)


def _quietly(undeclare: Callable[[], Any]) -> None:
    """Undeclare at the end of a run: the router may already be gone, which is no error here."""
    with contextlib.suppress(Exception):
        undeclare()


def _watch_sim(session: zenoh.Session, run_id: str, inbox: Inbox) -> zenoh.Subscriber[None]:
    """Queue a 'sim_gone' when the sim's token, once seen, disappears.

    A robot cut off from the run (a partition, or declared failed and then the run ended
    behind a broken link) would otherwise wait for an obs forever: losing the sim's token is
    the bus telling it that the run is over for it.
    """
    seen = threading.Event()

    def on_change(_key: str, alive: bool) -> None:
        if alive:
            seen.set()
        elif seen.is_set():
            inbox.put(("sim_gone", b""))

    return watch_liveliness(session, keys.alive_key(run_id, "sim", 0), on_change)


_LOADED: dict[str, Scenario] = {}
"""Scenario file -> its parsed scenario. A robot process loads one; a fork server loads it
before forking (agents/forkserver.py), and its robots inherit it instead of parsing the file
again (64 robots' TOML: ~40 ms each)."""


def loaded_scenario(path: str) -> Scenario:
    """The scenario in file ``path``, parsed once per process (and inherited across a fork)."""
    loaded = _LOADED.get(path)
    if loaded is None:
        loaded = _LOADED[path] = load_scenario(path)
    return loaded


def _lean_memory() -> None:
    """Keep a robot process small and quick to start: many of them share one host (issue 15).

    Its searches stay out of scipy (~11 MB), and glibc keeps a fixed mmap threshold: by
    default it raises the threshold each time a big block is freed, so the planner's
    temporary product arrays (megabytes on a 130x40 hall) would then come from the heap and
    stay there after use (lanes of 128 robots: 45.7 -> 40.8 MB at start-up).
    """
    avoid_scipy()
    compile_fast(Obs, Share, Event, Control)  # before a fork server forks: once for all
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None).mallopt(_M_MMAP_THRESHOLD, 128 * 1024)  # glibc; elsewhere a no-op


_M_MMAP_THRESHOLD = -3  # glibc's malloc.h


def prepare(config: RobotConfig) -> tuple[Mind[Any], Any]:
    """The robot's mind and initial state, warmed up: everything a robot does before the bus.

    Only the chosen mind's modules are imported (minds.select), so what this loads is what
    the robot process holds; tests/agents/test_robot_imports.py checks it.
    """
    _lean_memory()
    scenario = loaded_scenario(config.scenario).with_overrides(
        seed=config.seed, max_ticks=config.max_ticks
    )
    if not 0 <= config.robot < len(scenario.robots):
        raise TlswarmError(f"robot {config.robot}: the scenario has {len(scenario.robots)} robots")
    task = scenario.task_of(config.robot)
    if task is None:
        raise TlswarmError(f"robot {config.robot} has no task")
    # Every mind has the one interface of agents/minds/base.py (minds.select picks which).
    mind: Mind[Any] = mind_for(scenario, config.robot)
    state = mind.initial()
    # Warm-up: the first step pays for lazy imports and caches (~0.5 s); do it before the
    # clock starts so tick 0 is as fast as the rest. step is pure, so the result is dropped.
    start = scenario.robots[config.robot].start
    here = Reading(cell=start, free=True, labels=tuple(sorted(scenario.grid.labels_at(start))))
    warm = Obs(tick=0, robot=config.robot, pose=(0.0, 0.0, 0.0), cell=start, readings=(here,))
    mind.step(state, warm, ())
    return mind, state


def main(config: RobotConfig) -> int:
    """Run robot ``config.robot`` until the run ends for it; every bus resource is released on
    every way out (an ExitStack, last declared first released)."""
    mind, state = prepare(config)
    run_id, i = config.run_id, config.robot
    with contextlib.ExitStack() as held:
        session = open_client(config.router, timestamping=True)  # for the cached share
        held.callback(close_session, session)
        stop = threading.Event()
        bus = _Bus(session, run_id, i)
        held.callback(bus.close)

        def orphaned() -> None:
            stop.set()
            bus.inbox.put(("orphan", b""))

        watch_parent(config.parent, orphaned)
        # Share and status are batched (not express) and the cmd, sent last, is express: the
        # three leave in one batch, one write, in this order (the sim's listing of us as a
        # neighbour follows our cmd, so our share must not come after it).
        pubs = _Outputs(
            share=declare_cached_publisher(
                session, keys.robot_key(run_id, i, "share"), keep=SHARE_HISTORY, express=False
            ),
            status=declare_publisher(session, keys.robot_key(run_id, i, "status"), express=False),
            cmd=declare_publisher(session, keys.robot_key(run_id, i, "cmd")),
        )
        for pub in (pubs.share, pubs.status, pubs.cmd):
            held.callback(pub.undeclare)
        # The token comes last: once the coordinator sees it, every subscription is in place.
        token = declare_token(session, keys.alive_key(run_id, "robot", i))
        held.callback(_quietly, token.undeclare)
        sim_watch = _watch_sim(session, run_id, bus.inbox)
        held.callback(_quietly, sim_watch.undeclare)
        _serve(mind, state, bus, pubs, stop)
        # Leaving in order, the subscriptions go first (the stack then releases the rest; a
        # second undeclare is harmless): the router stops forwarding the run's last messages
        # to this robot before its links close. A BLOCK queue towards a closing link stalls
        # the router's forwarding (to the recorder too) until the link's lease ends.
        _quietly(sim_watch.undeclare)
        bus.close()
    return 0


@dataclass(frozen=True)
class _Outputs:
    share: Publisher
    status: Publisher
    cmd: Publisher


def _serve(mind: Mind[Any], state: Any, bus: _Bus, pubs: _Outputs, stop: threading.Event) -> None:
    """The lockstep loop: answer every Obs with Share, Status, Cmd; leave on the run's end."""
    while not stop.is_set():
        kind, data = bus.inbox.get()
        if kind == "obs":
            obs = decode_fast(Obs, data)
            if obs.final:
                return  # the run's last observation: recorded, never answered
            bus.follow(obs.tick, obs.neighbours)
            inbox = bus.collect(obs.tick - 1, obs.neighbours) if obs.tick > 0 else ()
            started = time.perf_counter()
            state, cmd, share, status = mind.step(state, obs, inbox)
            elapsed_ms = (time.perf_counter() - started) * 1000.0
            # Unchecked copy (the mind's Status was checked when built): replace() would run
            # the whole validation again, ~17 us a tick.
            status = status.trusted_with(wall_planning_ms=round(elapsed_ms, 3))
            bus.publish_share(pubs.share, share)
            pubs.status.put(status)
            pubs.cmd.put(cmd)
        elif kind == "event":
            if decode_fast(Event, data).kind == "end":
                return
        elif kind == "control":
            if decode_fast(Control, data).action == "stop":
                return
        else:
            return  # "sim_gone" or "orphan": the run is over for this robot


def parse_args(argv: Sequence[str] | None = None) -> RobotConfig:
    p = argparse.ArgumentParser(prog="python -m tlswarm.agents.robot", description=__doc__)
    p.add_argument("--router", required=True, help="router endpoint, tcp/127.0.0.1:PORT")
    p.add_argument("--run-id", required=True)
    p.add_argument("--scenario", required=True)
    p.add_argument("--robot", type=int, required=True)
    p.add_argument("--seed", type=int)
    p.add_argument("--max-ticks", type=int)
    p.add_argument("--parent", type=int, help="end when this process (the coordinator) is gone")
    a = p.parse_args(argv)
    return RobotConfig(
        router=a.router,
        run_id=a.run_id,
        scenario=a.scenario,
        robot=a.robot,
        seed=a.seed,
        max_ticks=a.max_ticks,
        parent=a.parent,
    )


def cli(argv: Sequence[str] | None = None) -> int:
    config = parse_args(argv)
    # SIGTERM from the coordinator: leave the loop through KeyboardInterrupt-free path.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    profile_dir = os.environ.get("TLSWARM_PROFILE")
    try:
        if profile_dir:  # developer aid: per-robot cProfile dumps, e.g. for the benchmarks
            import cProfile

            with cProfile.Profile() as prof:
                code = main(config)
            prof.dump_stats(os.path.join(profile_dir, f"robot-{config.robot}.prof"))
            return code
        return main(config)
    except TlswarmError as error:
        print(f"robot {config.robot}: {error}", file=sys.stderr)
        return exit_code(error)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(cli())
