"""Per-robot replay: a fresh planner fed a robot's logged obs and inbox, checked against the log."""

from __future__ import annotations

import dataclasses
import json
import marshal
import operator
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple

from tlswarm.agents.minds.base import Mind, MindKind, StepResult
from tlswarm.agents.minds.select import in_traffic, mind_for
from tlswarm.agents.minds.single import RobotState, SingleMind
from tlswarm.agents.minds.steered import Steered
from tlswarm.agents.planning.explore import Knowledge
from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.scenario import Scenario
from tlswarm.logs.reader import RunLog
from tlswarm.wire.codec import WALL_FIELDS, decode_fast, strip_wall
from tlswarm.wire.messages import Action, Obs, Reading, Share, WireError, to_dict

if TYPE_CHECKING:
    from tlswarm.logs.replay import Divergence

# tlswarm.logs.replay (ReplayError, the field-by-field comparison of a divergence) is imported
# where it is used: an identical replay needs none of it, and its import is a few ms of the
# whole command's start (``tlswarm replay RUN --robot ID``).


def _replay_error(message: str) -> Exception:
    """A ``logs.replay.ReplayError`` (a log that cannot be replayed as asked: exit 2)."""
    from tlswarm.logs.replay import ReplayError

    return ReplayError(message)


def _same(mind: Mind[Any]) -> Mind[Any]:
    return mind


@dataclass(frozen=True, kw_only=True)
class Planner:
    """How replay changes the mind the robot process ran (``agents.minds.select.mind_for``).

    ``wrap`` takes the process's mind and returns the one to replay with (a mind of
    ``agents.minds.base``: its initial state and step are replay's). This is the injection
    point for checking that replay can fail: a planner whose parameters differ from the one
    that ran (``TRANSPOSED`` changes the tie-breaking) must make the comparison find a
    divergence.
    """

    name: str
    wrap: Callable[[Mind[Any]], Mind[Any]] = _same


REFERENCE = Planner(name="tlswarm.agents.minds.select.mind_for")
"""The planner every robot process runs."""


# --- a planner with another tie-breaking rule --------------------------------------------------
# explore.decide ranks equally good frontier cells by (row, col) and its breadth-first search
# expands moves in the order N, S, W, E. Running the same planner on the transposed map (rows
# and columns swapped) and mapping the answer back keeps every decision rule except those tie
# breaks: frontiers then rank by (col, row) and moves expand W, E, N, S.
_T_ACTION: dict[str, Action] = {
    "N": "W",
    "W": "N",
    "S": "E",
    "E": "S",
    "stay": "stay",
    "serve": "serve",
}


def _t(cell: Any) -> tuple[int, int]:
    return (int(cell[1]), int(cell[0]))


def _t_readings(readings: tuple[Reading, ...]) -> tuple[Reading, ...]:
    return tuple(replace(r, cell=_t(r.cell)) for r in readings)


def _t_state(state: RobotState) -> RobotState:
    k = state.knowledge
    knowledge = Knowledge(known=k.known.T, free=k.free.T, labels=k.labels.T)
    return replace(
        state,
        knowledge=knowledge,
        cell=None if state.cell is None else _t(state.cell),
        plan=tuple(_t(c) for c in state.plan),
        frontier=None if state.frontier is None else _t(state.frontier),
    )


@dataclass(frozen=True, eq=False)
class Transposed:
    """A transposable mind run on the transposed world: obs and shares in, messages out, are
    mapped through the transposition, and so is its initial state (a ``single.RobotState``)."""

    kind: ClassVar[MindKind] = "single"
    transposable: ClassVar[bool] = False

    inner: Mind[RobotState]

    @property
    def robot(self) -> int:
        return self.inner.robot

    def initial(self) -> RobotState:
        return _t_state(self.inner.initial())

    def step(self, state: RobotState, obs: Obs, inbox: tuple[Share, ...]) -> StepResult[RobotState]:
        t_obs = replace(obs, cell=_t(obs.cell), readings=_t_readings(obs.readings))
        t_inbox = tuple(replace(s, cells=_t_readings(s.cells)) for s in inbox)
        state, cmd, share, status = self.inner.step(state, t_obs, t_inbox)
        cmd = replace(cmd, action=_T_ACTION[cmd.action])
        share = replace(share, cells=_t_readings(share.cells))
        status = replace(
            status,
            plan=tuple(_t(c) for c in status.plan),
            frontier=None if status.frontier is None else _t(status.frontier),
        )
        return state, cmd, share, status


def _true_free(state: RobotState) -> Any:
    return state.knowledge.free.T  # the transposed mind's map, in true cells


def _transposed(mind: Mind[Any]) -> Mind[Any]:
    if not mind.transposable:
        raise _replay_error(
            "the transposed planner applies to robots with their own task and an exact sensor "
            f"(the single-robot mind), not to this robot's {mind.kind} mind"
        )
    # The traffic rule stays outside the transposition: it reads and writes true cells.
    inner = mind.inner if isinstance(mind, Steered) else mind
    return Steered(inner=Transposed(inner=inner), free_of=_true_free)


TRANSPOSED = Planner(name="transposed tie-breaking", wrap=_transposed)
"""The reference planner with frontier ties broken by (col, row) and moves tried W, E, N, S."""


# --- replay ------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class RobotReplay:
    """How a robot's replayed outputs compare with its logged ones."""

    robot: int
    planner: str
    steps: int  # ticks stepped
    messages: int  # logged outputs compared
    divergence: Divergence | None
    wall_s: float
    note: str = ""

    @property
    def identical(self) -> bool:
        return self.divergence is None

    def describe(self) -> str:
        if self.divergence is not None:
            return f"robot {self.robot}: {self.divergence.describe()}"
        suffix = f", {self.note}" if self.note else ""
        return (
            f"robot {self.robot}: identical ({self.messages} messages, {self.steps} ticks{suffix})"
        )

    def to_json(self) -> dict[str, Any]:
        d = self.divergence
        return {
            "robot": self.robot,
            "planner": self.planner,
            "identical": self.identical,
            "ticks": self.steps,  # README "Ticks": the ticks this robot was stepped
            "messages": self.messages,
            "note": self.note,
            "wall_s": self.wall_s,
            "divergence": None if d is None else d.to_json(),
        }


_OUTPUTS = ("share", "status", "cmd")  # the order the robot publishes them


# --- comparing outputs as bytes ---------------------------------------------------------------
# The logged outputs are the robot's own `wire.codec.encode` bytes. Encoding the replayed
# output the same way and comparing bytes settles the common case (identical) without parsing
# the logged payload or walking either; only a mismatch is parsed and walked field by field.

_NAMES: dict[type, tuple[str, ...]] = {}


def _fields(value: Any) -> dict[str, Any]:
    """A wire record as a dict of its fields (``json.dumps`` default hook; tuples stay tuples,
    which the C encoder writes as lists)."""
    names = _NAMES.get(type(value))
    if names is None:
        if not dataclasses.is_dataclass(value):
            raise TypeError(f"not a wire record: {type(value).__name__}")
        names = _NAMES[type(value)] = tuple(f.name for f in dataclasses.fields(value))
    return {name: getattr(value, name) for name in names}


# wire.codec.dumps's settings, so the bytes are those of wire.codec.encode; records are plain
# trees (no cycles), so the circular-reference bookkeeping per list (a plan has dozens) is off.
_ENCODER = json.JSONEncoder(
    sort_keys=True, separators=(",", ":"), allow_nan=False, default=_fields, check_circular=False
)


try:  # the C encoder made once: JSONEncoder.encode builds a new one on every call (~3 us)
    from json.encoder import c_make_encoder as _c_make_encoder  # type: ignore[attr-defined]
    from json.encoder import encode_basestring_ascii as _ascii
except ImportError:  # pragma: no cover - CPython always has it
    _c_make_encoder = None
_C_ENCODE = (
    None
    if _c_make_encoder is None
    else _c_make_encoder(None, _fields, _ascii, None, ":", ",", True, False, False)
)


def _encode(data: Any) -> str:
    """``_ENCODER.encode(data)`` (the same text; ValueError for a NaN or infinity)."""
    if _C_ENCODE is None:  # pragma: no cover
        return _ENCODER.encode(data)
    return "".join(_C_ENCODE(data, 0))


def _number_of(field: str) -> re.Pattern[bytes]:
    # In canonical JSON a key is `"name":` and no string value can contain that sequence
    # (a quote inside a string is escaped), so this finds the field's value and only it.
    return re.compile(b'"' + field.encode() + rb'":(-?[0-9][0-9.eE+-]*)')


_WALL_NUMBERS = {
    name: tuple((field, _number_of(field)) for field in fields)
    for name, fields in WALL_FIELDS.items()
}


_CELL_TEXT: dict[tuple[int, int], str] = {}


def _cells_text(cells: tuple[tuple[int, int], ...]) -> str | None:
    """The JSON of a tuple of cells (a plan), from cached cell texts; None if not all cells.

    The C encoder spends most of a Status on its plan (dozens of two-int lists); the cells of a
    run are few and recur, so their texts are made once. Types are checked before the lookup:
    ``(1.0, 2)`` and ``(True, 2)`` equal ``(1, 2)`` as keys but are written differently.
    """
    texts = _CELL_TEXT
    out = []
    for cell in cells:
        if type(cell) is not tuple or len(cell) != 2:
            return None
        r, c = cell
        if type(r) is not int or type(c) is not int:
            return None
        text = texts.get(cell)
        if text is None:
            text = texts[cell] = f"[{r},{c}]"
        out.append(text)
    return "[" + ",".join(out) + "]"


_PLANS_LIMIT = 4096


_LAST = b""  # the key of the last plan in a plans memo (marshal never writes no bytes)


def _plan_text(cells: tuple, plans: dict[bytes, Any] | None) -> str | None:
    """``_cells_text(cells)``, remembered in ``plans`` (one replay's plans recur tick after tick).

    The key is the plan's ``marshal`` bytes (version 2, no back-references), which tell ints,
    bools and floats apart, refuse subclasses and depend on values only, so equal keys are
    plans written the same way; hashing a tuple alone would take ``(1.0, 2)`` for ``(1, 2)``.
    Under ``_LAST`` the last plan is kept with its text: a robot on its way reports the same
    plan less its first cell the next tick, the very same cell objects (whose types were
    checked when that text was made), and then the text is the last one less its first cell.
    """
    if plans is None:
        return _cells_text(cells)
    last = plans.get(_LAST)
    if last is not None:
        prev, prev_text, first = last
        n = len(cells)
        if n == len(prev) - 1 and n > 0 and all(map(operator.is_, cells, prev[1:])):
            # "[" + first + "," + rest + "]" -> "[" + rest + "]"
            text = "[" + prev_text[len(first) + 2 :]
            plans[_LAST] = (cells, text, _CELL_TEXT[cells[0]])
            return text
        if cells is prev:
            return prev_text
    try:
        key = marshal.dumps(cells, 2)
    except ValueError:  # an unmarshallable value (a subclass): no memo
        return _cells_text(cells)
    text = plans.get(key)
    if text is None:
        text = _cells_text(cells)
        if text is None:
            return None
        if len(plans) >= _PLANS_LIMIT:
            plans.clear()
        plans[key] = text
    if cells:
        plans[_LAST] = (cells, text, _CELL_TEXT[cells[0]])
    return text


_LONG = 8  # tuples of cells longer than this are written from cached cell texts


# The private records of this module are NamedTuples, not frozen dataclasses: as immutable,
# and a tenth of the class-creation time (the generated methods of a dataclass are compiled at
# import, about 1 ms a class here, on the path of a command that should start at once).


class _Shape(NamedTuple):
    """Per wire type: its field names and wall fields (with their patterns)."""

    names: tuple[str, ...]
    walls: tuple[tuple[str, re.Pattern[bytes]], ...]


_SHAPES: dict[type, _Shape] = {}


def _shape(cls: type) -> _Shape:
    names = _NAMES.get(cls)
    if names is None:
        names = _NAMES[cls] = tuple(f.name for f in dataclasses.fields(cls))
    shape = _SHAPES[cls] = _Shape(names=names, walls=_WALL_NUMBERS.get(cls.__name__, ()))
    return shape


def _same_bytes(value: Any, logged: bytes, plans: dict[bytes, Any] | None = None) -> bool:
    """Whether ``value`` encodes to the ``logged`` bytes, its wall fields taken from the log.

    ``plans``: a dict kept for one replay, where the texts of its plans are remembered.
    """
    cls = type(value)
    shape = _SHAPES.get(cls)
    if shape is None:
        if not dataclasses.is_dataclass(value):
            raise TypeError(f"not a wire record: {cls.__name__}")
        shape = _shape(cls)
    data = {name: getattr(value, name) for name in shape.names}
    for field, pattern in shape.walls:
        found = pattern.search(logged)
        if found is None:
            return False  # not the codec's shape: the slow comparison decides
        text = found.group(1)
        try:
            data[field] = float(text) if any(c in text for c in b".eE") else int(text)
        except ValueError:  # not a number (`1-2`) or too long: the slow comparison decides
            return False
    spliced = []
    plain = data
    for field in shape.names:
        # Any long tuple may be one of cells (a plan); _plan_text answers None for any other
        # (it checks every item is a pair of exact ints), and the encoder writes it then.
        v = data[field]
        if type(v) is tuple and len(v) > _LONG:
            cells = _plan_text(v, plans)
            if cells is not None:
                if plain is data:
                    plain = dict(data)
                data[field] = ()
                spliced.append((f'"{field}":[]', f'"{field}":{cells}'))
    try:
        text = _encode(data)
    except ValueError:
        return False
    for empty, full in spliced:
        # A key is `"name":` and no string value can contain that sequence (quotes inside
        # strings are escaped), so a single match is the field itself; otherwise re-encode.
        if text.count(empty) != 1:
            return _encode(plain).encode() == logged
        text = text.replace(empty, full)
    return text.encode() == logged


def _decode(log: RunLog, cls: type, data: bytes, what: str, memo: dict) -> Any:
    """A logged input, decoded; a payload that does not fit its type is a damaged log."""
    try:
        return decode_fast(cls, data, memo)
    except WireError as error:
        raise _replay_error(f"{log.path}: {what} does not fit its type: {error}") from None


def heard_by(robot: int) -> Callable[[str], bool]:
    """The topics a robot's replay reads (``open_log``'s filter): the robot's own obs and
    outputs, and every robot's shares (its inbox is the neighbours' shares of the tick before);
    not the clock, the events or the other robots' obs, cmd and status."""
    own = {f"robot/{robot}/{name}" for name in ("obs", *_OUTPUTS)}

    def wanted(topic: str) -> bool:
        parts = topic.split("/")
        if len(parts) != 5 or parts[0] != "tlswarm" or parts[2] != "robot":
            return False
        return parts[4] == "share" or "/".join(parts[2:]) in own

    return wanted


def replay_robot(
    log: RunLog,
    robot: int,
    *,
    planner: Planner = REFERENCE,
    task: str | None = None,
) -> RobotReplay:
    """Step a fresh mind on ``robot``'s logged obs and inbox; compare cmd, share and status.

    The inbox of tick k is what the robot process waits for: the Share(k-1) of every robot in
    Obs(k).neighbours, taken from the log. ``task`` replaces the robot's task formula (another
    way to make the check fail on purpose). The comparison stops at the first divergence.
    """
    scenario = _scenario_of(log, robot)
    started = time.perf_counter()
    mind = _mind_of(scenario, robot, planner, task)
    logged = _Logged.of(log, robot)
    state = mind.initial()
    decoded_shares: dict[tuple[int, int], Share] = {}
    memo: dict = {}  # wire.codec.decode_fast's memo for this log's payloads
    plans: dict[bytes, Any] = {}  # _same_bytes's texts of this replay's plans
    steps = compared = 0
    divergence: Divergence | None = None
    for tick in range(logged.last_out + 1):
        data = logged.obs.get(tick)
        if data is None:
            raise _replay_error(
                f"{log.path}: robot {robot}'s obs of tick {tick} is missing from the log, "
                "but the robot answered later ticks; the log is damaged"
            )
        obs = _decode(log, Obs, data, f"robot {robot}'s obs of tick {tick}", memo)
        inbox = []
        if tick > 0:
            for j in obs.neighbours:
                if j == robot:
                    continue
                key = (tick - 1, j)
                heard = decoded_shares.get(key)
                if heard is None and key in logged.shares:
                    what = f"robot {j}'s share of tick {tick - 1}"
                    heard = decoded_shares[key] = _decode(
                        log, Share, logged.shares[key], what, memo
                    )
                if heard is not None:
                    inbox.append(heard)
        state, cmd, share, status = mind.step(state, obs, tuple(inbox))
        steps += 1
        n, divergence = logged.compare(
            tick, (("share", share), ("status", status), ("cmd", cmd)), plans
        )
        compared += n
        if divergence is not None:
            break
        # Shares older than the previous tick are never needed again.
        if len(decoded_shares) > 64:
            for key in [k for k in decoded_shares if k[0] < tick - 1]:
                del decoded_shares[key]
    note = "" if log.complete else "up to the cut of a log cut short"
    return RobotReplay(
        robot=robot,
        planner=planner.name,
        steps=steps,
        messages=compared,
        divergence=divergence,
        wall_s=time.perf_counter() - started,
        note=note,
    )


def _scenario_of(log: RunLog, robot: int) -> Scenario:
    """The logged scenario, for a robot it has; a log that cannot give it is refused."""
    if robot not in log.robots:
        listed = ", ".join(map(str, log.robots)) or "none"
        raise _replay_error(f"{log.path}: no robot {robot} in this log (robots: {listed})")
    if not log.scenario:
        raise _replay_error(
            f"{log.path}: the log has no scenario text in its metadata (the run ended before "
            "its Meta message was recorded); cannot build the robot's planner"
        )
    scenario = parse_scenario(log.scenario, source=f"{log.path} (scenario)")
    if not any(r.id == robot for r in scenario.robots):
        raise _replay_error(f"{log.path}: robot {robot} is not in the logged scenario")
    return scenario


def _mind_of(scenario: Scenario, robot: int, planner: Planner, task: str | None) -> Mind[Any]:
    """The mind the robot process built (``mind_for``), with the task override and the
    planner's change applied."""
    mind = mind_for(scenario, robot)
    if task is not None:
        if mind.kind != "single":
            raise _replay_error(
                f"robot {robot} runs the {mind.kind} mind; a task override applies only to a "
                "robot with its own task and an exact sensor (the single-robot mind)"
            )
        mind = in_traffic(SingleMind.build(scenario, robot, task=task))
    return planner.wrap(mind)


class _Logged(NamedTuple):
    """One robot's logged payloads by tick: its obs and outputs, and every robot's shares."""

    log: RunLog
    robot: int
    obs: dict[int, bytes]
    outputs: dict[str, dict[int, bytes]]
    shares: dict[tuple[int, int], bytes]
    topics: dict[str, str | None]  # output name -> its logged topic, if any
    last_out: int

    @staticmethod
    def of(log: RunLog, robot: int) -> _Logged:
        obs_topic = log.topics("obs", robot)
        out_topics = {name: log.topics(name, robot) for name in _OUTPUTS}
        share_topics = set(log.topics("share"))
        obs_data: dict[int, bytes] = {}
        outputs: dict[str, dict[int, bytes]] = {name: {} for name in _OUTPUTS}
        shares: dict[tuple[int, int], bytes] = {}
        robot_of_share: dict[str, int] = {}
        for t in share_topics:
            sender = log.channels[t].robot
            assert sender is not None  # a share topic is robot/<i>/share: it names its robot
            robot_of_share[t] = sender
        topic_kind = {t: name for name, ts in out_topics.items() for t in ts}
        own_obs = obs_topic[0] if obs_topic else None
        for tick, topic, _sequence, _publish, data in log.rows:
            if topic in topic_kind:
                outputs[topic_kind[topic]].setdefault(tick, data)
            if topic in share_topics:
                shares.setdefault((tick, robot_of_share[topic]), data)
            elif topic == own_obs:
                obs_data.setdefault(tick, data)
        topics = {name: ts[0] if ts else None for name, ts in out_topics.items()}
        last_out = max((t for per in outputs.values() for t in per), default=-1)
        return _Logged(log, robot, obs_data, outputs, shares, topics, last_out)

    def channel(self, name: str) -> str:
        """An output's channel as a divergence names it (``logs.replay.channel_of``)."""
        from tlswarm.logs.replay import channel_of

        topic = self.topics[name]
        return channel_of(self.log, topic) if topic else f"robot/{self.robot}/{name}"

    def compare(
        self, tick: int, replayed: tuple[tuple[str, Any], ...], plans: dict[bytes, Any]
    ) -> tuple[int, Divergence | None]:
        """How many of this tick's outputs were compared, and the first divergence."""
        compared = 0
        for name, value in replayed:
            logged = self.outputs[name].get(tick)
            if logged is None:
                if not self.log.complete and tick == self.last_out:
                    continue  # the cut fell inside this tick
                from tlswarm.logs.replay import NOTHING, Divergence

                return compared, Divergence(
                    tick=tick,
                    channel=self.channel(name),
                    field="(message)",
                    logged=NOTHING,
                    replayed=strip_wall(to_dict(value)),
                )
            compared += 1
            if _same_bytes(value, logged, plans):
                continue
            from tlswarm.logs.replay import payload_difference

            divergence = payload_difference(self.channel(name), tick, logged, to_dict(value))
            if divergence is not None:
                return compared, divergence
        return compared, None
