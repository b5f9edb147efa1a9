"""The simulator process: the lockstep clock over Zenoh around the pymunk world."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import queue
import signal
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import zenoh

from tlswarm.agents.scenario import load_scenario
from tlswarm.core.errors import RuntimeFailure, TlswarmError
from tlswarm.core.scenario import Scenario
from tlswarm.core.signals import routed_signals
from tlswarm.sim.jam import JamWatch
from tlswarm.sim.world import Service, World, make_noise
from tlswarm.wire import keys
from tlswarm.wire.codec import decode_fast, decode_json, dumps, encode
from tlswarm.wire.lifeline import watch_parent
from tlswarm.wire.messages import Clock, Cmd, Event, Obs, Reading, Seen, WireError, to_dict
from tlswarm.wire.session import (
    close_session,
    declare_publisher,
    declare_token,
    open_client,
    watch_liveliness,
)

START_TIMEOUT_S = 60.0
MATCH_TIMEOUT_S = 2.0  # how long tick 0 waits for every robot's obs subscription to be routed


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """What ``python -m tlswarm.sim`` needs; ``None`` fields fall back to the scenario's values."""

    router: str
    run_id: str
    scenario: Path
    seed: int | None = None
    max_ticks: int | None = None
    deadline: float | None = None  # seconds to wait for every Cmd of a tick
    first_deadline: float | None = None  # the same for tick 0 (planners warm up); default 3x
    start_timeout: float = START_TIMEOUT_S
    parent: int | None = None  # end when this process (the coordinator) is gone

    def __post_init__(self) -> None:
        for name in ("deadline", "first_deadline"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise TlswarmError(f"--{name.replace('_', '-')} {value!r}: expected seconds > 0")
        if self.max_ticks is not None and self.max_ticks < 0:
            raise TlswarmError(f"--max-ticks {self.max_ticks}: expected an integer >= 0")


@dataclass
class Outcome:
    """How the lockstep ended (returned by ``run_lockstep``, mostly for tests)."""

    reason: str
    ticks: int
    failed: dict[int, str] = field(default_factory=dict)


class _Inputs:
    """Every input of the sim in one queue, so the main loop waits on one deadline.

    Items: ("cmd", bytes), ("alive", robot id, is_alive), ("control", bytes), ("stop", reason).
    Zenoh callbacks run on Zenoh threads: they only enqueue; decoding happens in the main loop.
    """

    def __init__(self) -> None:
        self.queue: queue.Queue[tuple[Any, ...]] = queue.Queue()
        self.held: list[tuple[Any, ...]] = []

    def put(self, *item: Any) -> None:
        self.queue.put(item)

    def get(self, timeout: float) -> tuple[Any, ...] | None:
        try:
            return self.queue.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            return None


class ObsEncoder:
    """``wire.codec.encode(obs)`` byte for byte, faster: reading fragments are cached.

    The codec walks every reading of every Obs each tick (most of the sim's cost with 32
    robots); the fragments of a cell's readings never change for an exact sensor, and noisy
    readings repeat too, so each is rendered once. Any Obs with doors (whose shape this does not
    render) goes through the codec, as does an InputObs. The tests compare both on every Obs
    of real runs.
    """

    def __init__(self) -> None:
        self._reading: dict[Reading, str] = {}
        self._readings: dict[int, tuple[tuple[Reading, ...], str]] = {}

    def _fragment(self, readings: tuple[Reading, ...]) -> str:
        got = self._readings.get(id(readings))
        if got is not None and got[0] is readings:
            return got[1]
        parts = []
        for reading in readings:
            text = self._reading.get(reading)
            if text is None:
                text = dumps(to_dict(reading)).decode()
                self._reading[reading] = text
            parts.append(text)
        text = ",".join(parts)
        # Keyed by identity (the sensor returns the same tuple for a cell when exact); the
        # tuple is kept in the value so its id cannot be reused while the entry lives.
        if len(self._readings) < 100_000:
            self._readings[id(readings)] = (readings, text)
        return text

    def encode(self, obs: Obs) -> bytes:
        if obs.doors or type(obs) is not Obs:  # doors, or an InputObs of a [synth] run
            return encode(obs)
        r, c = obs.cell
        x, y, t = obs.pose
        text = (
            f'{{"cell":[{r!r},{c!r}],"doors":[],"failed":{_ints(obs.failed)},'
            f'"final":{"true" if obs.final else "false"},'
            f'"neighbours":{_ints(obs.neighbours)},"pose":[{x!r},{y!r},{t!r}],'
            f'"readings":[{self._fragment(obs.readings)}],"robot":{obs.robot!r},'
            f'"robots":[{_seen(obs.robots)}],"served":{json.dumps(list(obs.served))},"tick":{obs.tick!r}}}'
        )
        return text.encode()


def served_event(tick: int, service: Service) -> Event:
    """The log's record of a served request: ``tick`` is the tick whose Obs report it."""
    detail = {"event": service.event, "cell": list(service.cell), "robots": list(service.robots)}
    return Event(tick=tick, kind="served", robot=service.robots[0], detail=dumps(detail).decode())


def _seen(robots: tuple[Seen, ...]) -> str:
    return ",".join(
        f'{{"cell":[{s.cell[0]!r},{s.cell[1]!r}],"contact":{"true" if s.contact else "false"},'
        f'"robot":{s.robot!r}}}'
        for s in robots
    )


def _ints(values: tuple[int, ...]) -> str:
    return "[" + ",".join(map(repr, values)) + "]"


def _robot_of(key: str) -> int | None:
    try:
        parsed = keys.parse_key(key)
    except WireError:
        return None
    return parsed.robot if parsed.robot is not None else parsed.index


def control_action(data: bytes) -> tuple[str, str]:
    """(action, reason) of a Control payload, read leniently: "start" may not be in the wire's
    Control type yet, and a malformed control message must not crash the clock."""
    try:
        obj = decode_json(data, "Control")
    except WireError:
        return ("", "")
    if not isinstance(obj, dict):
        return ("", "")
    return (str(obj.get("action", "")), str(obj.get("reason", "")))


class Bus:
    """The sim's Zenoh side: publishers, subscriptions and its liveliness token."""

    def __init__(
        self,
        session: zenoh.Session,
        run_id: str,
        robots: Iterable[int],
        inputs: _Inputs | None = None,
    ) -> None:
        self.session = session
        self.run_id = run_id
        self.inputs = inputs if inputs is not None else _Inputs()
        self._subs: list[zenoh.Subscriber[None]] = []
        # Not express: a tick's Clock and Obs leave in as few batches as Zenoh's tx task can
        # gather while we are still putting (a lone message goes out as soon as that task is
        # idle, so a batch costs no latency; measured 0.17-0.18 ms one-way either way).
        self.clock = declare_publisher(session, keys.clock_key(run_id), express=False)
        self.event = declare_publisher(session, keys.event_key(run_id))
        self.obs = {
            i: declare_publisher(session, keys.obs_key(run_id, i), express=False) for i in robots
        }
        inputs = self.inputs
        self._subs.append(
            session.declare_subscriber(
                keys.robot_wildcard(run_id, "cmd"),
                lambda s: inputs.put("cmd", s.payload.to_bytes()),
            )
        )
        self._subs.append(
            session.declare_subscriber(
                keys.control_key(run_id), lambda s: inputs.put("control", s.payload.to_bytes())
            )
        )
        pattern = f"{keys.run_prefix(run_id)}/alive/robot/*"
        self._subs.append(
            watch_liveliness(
                session, pattern, lambda key, alive: inputs.put("alive", _robot_of(key), alive)
            )
        )
        # The token comes last: once the coordinator sees it, every subscription is in place.
        self.token = declare_token(session, keys.alive_key(run_id, "sim", 0))

    def wait_matched(self, robots: Iterable[int], timeout: float) -> None:
        """Wait (bounded) until the router routes each robot's obs key to a subscriber, so the
        first Obs is not dropped by write-side filtering before the interest has propagated."""
        deadline = time.monotonic() + timeout
        for i in robots:
            zpub: Any = getattr(self.obs[i], "_publisher", None)  # wire.session.Publisher's handle
            if getattr(zpub, "matching_status", None) is None:
                return
            while not zpub.matching_status.matching and time.monotonic() < deadline:
                time.sleep(0.002)

    def __enter__(self) -> Bus:
        return self

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _value: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare the subscriptions, publishers and token (the session stays open)."""
        for sub in self._subs:
            with contextlib.suppress(Exception):
                sub.undeclare()
        for pub in (self.clock, self.event, *self.obs.values()):
            pub.undeclare()
        with contextlib.suppress(Exception):
            self.token.undeclare()


def wait_for_start(inputs: _Inputs, timeout: float) -> tuple[bool, str]:
    """Block until Control "start" (True) or "stop"/a signal (False, reason); other inputs that
    arrive meanwhile (liveliness) are kept for the lockstep."""
    deadline = time.monotonic() + timeout
    while True:
        item = inputs.get(deadline - time.monotonic())
        if item is None:
            raise RuntimeFailure(
                f"sim: no Control 'start' on the control key within {timeout:g} s "
                "(is the coordinator running and connected to the same router?)"
            )
        if item[0] == "control":
            action, reason = control_action(item[1])
            if action == "start":
                return True, ""
            if action == "stop":
                return False, f"stopped: {reason}" if reason else "stopped"
        elif item[0] == "stop":
            return False, f"stopped: {item[1]}"
        else:
            inputs.held.append(item)


class Lockstep:
    """The clock: publish Clock(k) and Obs(k), collect Cmd(k), apply, step; end deterministically.

    The deadline is the only wall-clock value, and it only decides *whether* a robot failed; on
    a stop (Control or signal) the commands received are applied, missing ones count as "stay"
    and nobody is declared failed.
    """

    def __init__(
        self,
        world: World,
        scenario: Scenario,
        bus: Bus,
        *,
        deadline: float,
        first_deadline: float,
        log: Callable[[str], None] = lambda text: print(text, file=sys.stderr),
    ) -> None:
        self.world = world
        self.scenario = scenario
        self.bus = bus
        self.deadline = deadline
        self.first_deadline = first_deadline
        self.log = log
        self.noise = make_noise(scenario.seed, [r.id for r in world.robots])
        self.vanished: set[int] = set()
        self.seen_alive: set[int] = set()
        self.encoder = ObsEncoder()

    def _on_alive(self, robot: int | None, alive: bool) -> None:
        if robot is None:
            return
        if alive:
            self.seen_alive.add(robot)
            self.vanished.discard(robot)
        elif robot in self.seen_alive:
            self.vanished.add(robot)

    def run(self) -> Outcome:
        bus, world = self.bus, self.world
        for item in bus.inputs.held:
            if item[0] == "alive":
                self._on_alive(item[1], item[2])
        bus.inputs.held.clear()
        state, obs = world.reset(self.noise)
        bus.wait_matched(state.live, MATCH_TIMEOUT_S)
        failed: dict[int, str] = {}
        max_ticks = self.scenario.max_ticks
        watch = JamWatch.start(self.scenario.jam_ticks, state)
        reason = ""
        while True:
            tick = state.tick
            if tick >= max_ticks:
                reason = f"max_ticks {max_ticks} reached"
                break
            bus.clock.put(Clock(tick=tick, time=state.time, final=False))
            for o in obs:
                bus.obs[o.robot].put_bytes(self.encoder.encode(o))
            live = set(state.live)
            cmds, lost, stop = self._collect(tick, live)
            for i in sorted(lost):
                why = lost[i]
                failed[i] = why
                bus.event.put(Event(tick=tick, kind="robot_failed", robot=i, detail=why))
                self.log(f"sim: robot {i} failed at tick {tick}: {why}")
            survivors = live - set(lost)
            actions = {i: cmds[i].action if i in cmds else "stay" for i in survivors}
            serve = {i: cmds[i].serve for i in cmds if i in survivors}
            state, obs = world.step(state, actions, self.noise, fail=sorted(lost), serve=serve)
            for service in state.services:
                bus.event.put(served_event(state.tick, service))
            watch, jam = watch.observe(state, {i: cmds[i].done for i in survivors if i in cmds})
            if stop is not None:
                reason = stop
                break
            if not survivors:
                reason = "every robot failed"
                break
            if all(i in cmds and cmds[i].done for i in survivors):
                reason = "every live robot is done"
                break
            if jam is not None:
                # After the done check, before the next tick's max_ticks check: a replay with
                # max_ticks = K (logs/replay.py) ends at the same tick the same way.
                bus.event.put(
                    Event(tick=state.tick, kind="jammed", robot=None, detail=jam.detail())
                )
                reason = f"jammed: {jam.detail()}"
                break
        # The final tick K: Clock(K, final) first (robots leave on it), then Obs(K) so the log
        # holds every robot's final pose and cell, then the end event.
        bus.clock.put(Clock(tick=state.tick, time=state.time, final=True))
        for o in obs:
            bus.obs[o.robot].put_bytes(self.encoder.encode(dataclasses.replace(o, final=True)))
        bus.event.put(Event(tick=state.tick, kind="end", robot=None, detail=reason))
        return Outcome(reason=reason, ticks=state.tick, failed=failed)

    def _collect(
        self, tick: int, live: set[int]
    ) -> tuple[dict[int, Cmd], dict[int, str], str | None]:
        """Cmd(tick) of every live robot until the deadline: (cmds, robots lost with why, stop)."""
        inputs = self.bus.inputs
        wait = self.first_deadline if tick == 0 else self.deadline
        deadline = time.monotonic() + wait
        cmds: dict[int, Cmd] = {}
        lost: dict[int, str] = {i: "liveliness token lost" for i in self.vanished & live}
        pending = live - set(lost)
        while pending:
            item = inputs.get(deadline - time.monotonic())
            if item is None:
                break
            kind = item[0]
            if kind == "cmd":
                try:
                    cmd = decode_fast(Cmd, item[1])
                except WireError as error:
                    self.log(f"sim: tick {tick}: ignored a malformed Cmd: {error}")
                    continue
                if cmd.robot in pending and cmd.tick == tick:
                    cmds[cmd.robot] = cmd
                    pending.discard(cmd.robot)
                elif cmd.tick > tick:
                    self.log(
                        f"sim: tick {tick}: ignored Cmd of robot {cmd.robot} for tick {cmd.tick}"
                    )
            elif kind == "alive":
                self._on_alive(item[1], item[2])
                robot = item[1]
                if robot in self.vanished and robot in live and robot not in lost:
                    lost[robot] = "liveliness token lost"
                    pending.discard(robot)
                    cmds.pop(robot, None)
            elif kind == "control":
                action, why = control_action(item[1])
                if action == "stop":
                    return cmds, {}, f"stopped: {why}" if why else "stopped"
            elif kind == "stop":
                return cmds, {}, f"stopped: {item[1]}"
        for i in sorted(pending):
            lost[i] = f"no Cmd for tick {tick} within {wait:g} s"
        return cmds, lost, None


def main(config: SimConfig) -> int:
    """Run the simulator of one run; returns the exit code (0 after any orderly end).

    The signal handlers, the session and the bus are held by one ExitStack: released on
    every way out, in the reverse order (bus, session, then the previous handlers).
    """
    scenario = load_scenario(config.scenario).with_overrides(
        seed=config.seed, max_ticks=config.max_ticks
    )
    keys.check_run_id(config.run_id)
    world = World.from_scenario(scenario)
    deadline = config.deadline if config.deadline is not None else float(scenario.deadline)
    first = config.first_deadline if config.first_deadline is not None else 3.0 * deadline
    inputs = _Inputs()
    with contextlib.ExitStack() as stack:
        stack.enter_context(
            routed_signals(lambda signum, _frame: inputs.put("stop", signal.Signals(signum).name))
        )
        session = open_client(config.router)
        stack.callback(close_session, session)
        bus = stack.enter_context(
            Bus(session, config.run_id, [r.id for r in scenario.robots], inputs)
        )
        watch_parent(config.parent, lambda: inputs.put("stop", "coordinator gone"))
        started, why = wait_for_start(inputs, config.start_timeout)
        if not started:
            bus.event.put(Event(tick=0, kind="end", robot=None, detail=why))
            return 0
        outcome = Lockstep(world, scenario, bus, deadline=deadline, first_deadline=first).run()
        print(f"sim: {outcome.reason} at tick {outcome.ticks}", file=sys.stderr)
        return 0
