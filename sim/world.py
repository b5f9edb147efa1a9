"""The pymunk world: wall segments, circle robots, the motion-primitive controller and `step`."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pymunk

from tlswarm.core.grid import MOVES, Cell, Grid
from tlswarm.core.scenario import Scenario
from tlswarm.sim.doors import SECONDS_PER_MINUTE, DoorChain, DoorSpec, door_edges, overlaps
from tlswarm.sim.sensing import SensingSpec, Sensor, neighbours, unchecked
from tlswarm.sim.streams import MOTION_STREAM, SENSING_STREAM, sim_stream
from tlswarm.wire.messages import Door, InputObs, Obs, Seen

if TYPE_CHECKING:
    from tlswarm.sim.inputs import Inputs

Pose = tuple[float, float, float]

# Heading of each move in the world frame (x = column axis, y = row axis, y grows downwards
# like the map text, angles from +x towards +y).
HEADINGS: dict[str, float] = {"E": 0.0, "S": math.pi / 2, "W": math.pi, "N": -math.pi / 2}
ACTIONS = ("stay", "N", "S", "E", "W", "serve")

CONTACT_SLACK = 0.02  # cells: bodies this much beyond touching still count as in contact
POSE_DIGITS = 6  # poses on the wire are rounded to the micrometre (cell_size 1 = 1 m)
# pymunk collision types, set only in worlds with doors (a world without doors is unchanged)
ROBOT_TYPE = 1
DOOR_TYPE = 2


@dataclass(frozen=True, kw_only=True)
class RobotNoise:
    """The two noise generators of one robot: motion slip and sensor label noise."""

    motion: np.random.Generator
    sensing: np.random.Generator


def make_noise(seed: int, robot_ids: Iterable[int]) -> dict[int, RobotNoise]:
    """One generator per robot and noise source, from ``SeedSequence(seed)`` (sim/streams.py).

    The key of robot ``i``'s source ``s`` is ``spawn_key=(SIM_STREAM, i, s)``, which is what
    ``SeedSequence(seed).spawn(..)[SIM_STREAM].spawn(..)[i].spawn(2)[s]`` gives; spelling the
    key out makes a robot's streams independent of how many robots the run has.
    """
    return {
        i: RobotNoise(
            motion=sim_stream(seed, i, MOTION_STREAM), sensing=sim_stream(seed, i, SENSING_STREAM)
        )
        for i in sorted(robot_ids)
    }


@dataclass(frozen=True, kw_only=True)
class Physics:
    """Body and controller parameters, in cells and control periods (scaled by cell_size)."""

    radius: float = 0.3  # robot radius, cells
    wall_radius: float = 0.01  # half-thickness of wall segments, cells
    substeps: int = 20  # fixed-dt pymunk steps per control period
    max_speed: float = 1.5  # speed cap, cells per control period (nominal move = 1)
    iterations: int = 10  # pymunk solver iterations
    slop: float = 0.002  # allowed overlap of shapes, cells
    replans: int = 2  # velocity updates per control period (must divide substeps)

    def __post_init__(self) -> None:
        if not 0.0 < self.radius < 0.5:
            raise ValueError(f"robot radius must lie in (0, 0.5) cells, got {self.radius!r}")
        if self.substeps < 1 or self.iterations < 1:
            raise ValueError("substeps and iterations must be >= 1")
        if self.replans < 1 or self.substeps % self.replans:
            raise ValueError("replans must be >= 1 and divide substeps")
        # A body may move at most max_speed / substeps cells per substep; it must stay below the
        # radius so a body never tunnels through a wall segment in one substep.
        if self.max_speed / self.substeps >= self.radius:
            raise ValueError("max_speed / substeps must be below the robot radius (tunnelling)")
        if self.max_speed < 1.0:
            raise ValueError("max_speed must be >= 1 cell per control period")


@dataclass(frozen=True, kw_only=True)
class RobotState:
    """One robot after a tick: the cell holding its body centre, its pose, failed or not."""

    id: int
    cell: Cell
    pose: Pose
    failed: bool = False
    served: tuple[str, ...] = ()
    # The robot's move of the period that led here was lost to a slip (World.slip_ticks > 1
    # lets the slip go on into the next period).
    slipping: bool = False


@dataclass(frozen=True, kw_only=True)
class Service:
    """One request served in the last control period: the event, its cell, who served it."""

    event: str
    cell: Cell
    robots: tuple[int, ...]


@dataclass(frozen=True, kw_only=True)
class WorldState:
    """The world after ``tick`` control periods (robots in id order).

    ``services`` lists the requests served during the period that led to this state, ordered
    by their lowest robot id (one entry per event, however many robots served it jointly).
    ``doors``: each door's open flag at ``time`` (World.doors order); the walls keep this
    state through the next control period.
    """

    tick: int
    time: float
    robots: tuple[RobotState, ...]
    services: tuple[Service, ...] = ()
    doors: tuple[bool, ...] = ()
    # The [synth] task's inputs true at this tick (sim/inputs.py), sorted; () without [synth].
    inputs: tuple[str, ...] = ()

    @property
    def failed(self) -> tuple[int, ...]:
        return tuple(r.id for r in self.robots if r.failed)

    @property
    def live(self) -> tuple[int, ...]:
        return tuple(r.id for r in self.robots if not r.failed)

    def robot(self, robot_id: int) -> RobotState:
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise KeyError(robot_id)


@dataclass(frozen=True, kw_only=True)
class RobotSetup:
    """A robot as the world needs it: id, start cell, radio range in cells."""

    id: int
    start: Cell
    comm_range: float = math.inf


def wall_segments(grid: Grid) -> list[tuple[Cell, Cell]]:
    """Edges between free and wall cells (outside = wall), merged into maximal straight runs.

    Returned in a fixed order (horizontal runs top to bottom, then vertical runs left to right)
    as pairs of lattice points ``((row, col), (row, col))``.
    """
    free = np.pad(grid.free, 1, constant_values=False)  # padded index = grid index + 1
    rows, cols = grid.shape
    out: list[tuple[Cell, Cell]] = []
    # Horizontal edges: lattice row y between padded rows y and y+1 (grid rows y-1 and y).
    for y in range(rows + 1):
        edge = free[y, 1:-1] != free[y + 1, 1:-1]
        out.extend(((y, a), (y, b)) for a, b in _runs(edge))
    for x in range(cols + 1):
        edge = free[1:-1, x] != free[1:-1, x + 1]
        out.extend(((a, x), (b, x)) for a, b in _runs(edge))
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True in a 1-D mask as half-open [start, end) index pairs."""
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    change = np.flatnonzero(np.diff(padded))
    return [(int(a), int(b)) for a, b in zip(change[::2], change[1::2], strict=True)]


@dataclass(eq=False)
class World:
    """One simulated world. The pymunk space is the only mutable part: ``step`` must be given
    the state it returned last (checked by tick), and everything else is passed in explicitly.
    """

    grid: Grid
    cell_size: float
    control_period: float
    robots: tuple[RobotSetup, ...]
    sensing: SensingSpec = field(default_factory=SensingSpec)
    slip: float = 0.0
    # Seeded actuator variability (docs/dice.md "Calibration"): a slip goes on into the next period
    # with probability 1 - 1/slip_ticks; each move's speed is scaled by a factor
    # min(1, max(0, 1 + speed_noise * z)), z standard normal. The defaults draw nothing extra.
    slip_ticks: float = 1.0
    speed_noise: float = 0.0
    physics: Physics = field(default_factory=Physics)
    propositions: Sequence[str] | None = None
    # Request type -> the robots that own it (team scenarios): such an event is served only when
    # every owner serves it from the same cell in the same tick. Other events (or owners None)
    # are served by whoever asks for them at a cell that holds them.
    owners: Mapping[str, Collection[int]] | None = None
    # Doors (sim/doors.py, docs/sim.md): switched by their own seeded chains (``seed`` is the
    # run's seed); a closed door stops bodies entering its cells, a body inside may leave.
    doors: tuple[DoorSpec, ...] = ()
    seed: int = 0
    # A [synth] scenario's environment inputs (sim/inputs.py): every Obs is then an InputObs
    # carrying them. None: plain Obs, exactly as before [synth] existed.
    inputs: Inputs | None = None

    def __post_init__(self) -> None:
        self.robots = tuple(sorted(self.robots, key=lambda r: r.id))
        ids = [r.id for r in self.robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robot ids must be distinct, got {ids}")
        for r in self.robots:
            if not self.grid.is_free(r.start):
                raise ValueError(f"robot {r.id} starts on {r.start}, which is not a free cell")
        if not 0.0 <= self.slip <= 1.0:
            raise ValueError(f"slip must lie in [0, 1], got {self.slip!r}")
        if not 1.0 <= self.slip_ticks < math.inf:
            raise ValueError(f"slip_ticks must be finite and >= 1, got {self.slip_ticks!r}")
        if not 0.0 <= self.speed_noise < math.inf:
            raise ValueError(f"speed_noise must be finite and >= 0, got {self.speed_noise!r}")
        if self.cell_size <= 0 or self.control_period <= 0:
            raise ValueError("cell_size and control_period must be positive")
        self.doors = tuple(self.doors)
        names = [d.name for d in self.doors]
        if len(set(names)) != len(names):
            raise ValueError(f"door names must be distinct, got {names}")
        taken: dict[Cell, str] = {}
        for d in self.doors:
            for cell in d.cells:
                if not self.grid.is_free(cell):
                    raise ValueError(f"door {d.name}: cell {cell} is not a free cell")
                if cell in taken:
                    raise ValueError(f"door {d.name}: cell {cell} is also door {taken[cell]}'s")
                taken[cell] = d.name
        self._chain = DoorChain(self.doors, self.seed) if self.doors else None
        self.sensor = Sensor(self.grid, self.sensing, self.propositions)
        self._comm = {r.id: float(r.comm_range) for r in self.robots}
        self._dt = self.control_period / self.physics.substeps
        self._vmax = self.physics.max_speed * self.cell_size / self.control_period
        self._tick = 0
        self._build_space()

    @staticmethod
    def from_scenario(scenario: Scenario, physics: Physics | None = None) -> World:
        """The world of a scenario: its map, robots, sensing, slip, doors, seed and inputs."""
        s = scenario
        inputs = None
        if s.synth is not None:
            from tlswarm.sim.inputs import Inputs

            inputs = Inputs(s.synth, int(s.seed), [d.name for d in s.doors], s)
        return World(
            grid=s.grid,
            cell_size=float(s.cell_size),
            control_period=float(s.control_period),
            robots=tuple(
                RobotSetup(
                    id=int(r.id),
                    start=(int(r.start[0]), int(r.start[1])),
                    comm_range=float(r.comm_range),
                )
                for r in s.robots
            ),
            sensing=SensingSpec.of(s.sensing),
            slip=float(s.motion.slip),
            slip_ticks=float(s.motion.slip_ticks),
            speed_noise=float(s.motion.speed_noise),
            physics=physics or Physics(),
            propositions=s.propositions(),
            owners=s.owners(),
            doors=tuple(
                DoorSpec(
                    name=d.name,
                    cells=tuple((int(r), int(c)) for r, c in d.cells),
                    open_rate=float(d.open_rate),
                    close_rate=float(d.close_rate),
                    open=bool(d.open),
                )
                for d in s.doors
            ),
            seed=int(s.seed),
            inputs=inputs,
        )

    @property
    def door_switches(self) -> tuple[tuple[float, str, bool], ...]:
        """Every door switch so far at its exact time: (minute, door, open after it)."""
        return tuple(self._chain.switches) if self._chain else ()

    # ---------------------------------------------------------------- construction

    def _build_space(self) -> None:
        cs = self.cell_size
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        space.iterations = self.physics.iterations
        space.sleep_time_threshold = math.inf  # bodies never sleep: keeps stepping uniform
        # Pymunk's defaults are in pixels (slop 0.1 would be a tenth of a 1 m cell): allow a
        # tiny overlap only, and push overlapping bodies apart by half the overlap per substep.
        space.collision_slop = self.physics.slop * cs
        space.collision_bias = 0.5 ** (1.0 / self._dt)
        static = space.static_body
        self._robot_of: dict[pymunk.Shape, int] = {}
        self._door_of: dict[pymunk.Shape, int] = {}
        segments = []
        for (r0, c0), (r1, c1) in wall_segments(self.grid):
            seg = pymunk.Segment(
                static, (c0 * cs, r0 * cs), (c1 * cs, r1 * cs), self.physics.wall_radius * cs
            )
            seg.friction = 0.0
            seg.elasticity = 0.0
            segments.append(seg)
        space.add(*segments)
        self._bodies: dict[int, pymunk.Body] = {}
        for r in self.robots:  # id order: the insertion order fixes the solver's order
            body = pymunk.Body(mass=1.0, moment=math.inf)
            body.position = self.centre(r.start)
            shape = pymunk.Circle(body, self.physics.radius * cs)
            shape.friction = 0.0
            shape.elasticity = 0.0
            space.add(body, shape)
            self._bodies[r.id] = body
            if self.doors:
                shape.collision_type = ROBOT_TYPE
                self._robot_of[shape] = r.id
        self.space = space
        self._door_shapes: list[list[pymunk.Segment]] = []
        self._door_up = [False] * len(self.doors)
        self._exempt: list[frozenset[int]] = [frozenset()] * len(self.doors)
        if not self.doors:
            return
        for k, door in enumerate(self.doors):
            shapes = []
            for (r0, c0), (r1, c1) in door_edges(self.grid, door.cells):
                seg = pymunk.Segment(
                    static, (c0 * cs, r0 * cs), (c1 * cs, r1 * cs), self.physics.wall_radius * cs
                )
                seg.friction = 0.0
                seg.elasticity = 0.0
                seg.collision_type = DOOR_TYPE
                self._door_of[seg] = k
                shapes.append(seg)
            self._door_shapes.append(shapes)
        space.on_collision(ROBOT_TYPE, DOOR_TYPE, pre_solve=self._door_contact)

    def _door_contact(self, arbiter: pymunk.Arbiter, _space: pymunk.Space, _data: object) -> None:
        """A closed door's wall stops a body unless that body was inside the door's cells."""
        a, b = arbiter.shapes
        robot, door = (a, b) if a in self._robot_of else (b, a)
        if self._robot_of[robot] in self._exempt[self._door_of[door]]:
            arbiter.process_collision = False

    def _set_doors(self, state: WorldState) -> None:
        """Walls of the doors closed at ``state`` up, open ones down, in door order; a body
        already overlapping a closed door's cells is let through it for this period."""
        cs = self.cell_size
        for k, door in enumerate(self.doors):
            closed = not state.doors[k]
            if closed and not self._door_up[k]:
                self.space.add(*self._door_shapes[k])
            elif not closed and self._door_up[k]:
                self.space.remove(*self._door_shapes[k])
            self._door_up[k] = closed
            inside = set()
            if closed:
                for r in state.robots:
                    x, y = self._bodies[r.id].position
                    if overlaps(door.cells, x / cs, y / cs, self.physics.radius):
                        inside.add(r.id)
            self._exempt[k] = frozenset(inside)

    # ---------------------------------------------------------------- geometry

    def centre(self, cell: Cell) -> tuple[float, float]:
        """World coordinates ``(x, y)`` of a cell centre."""
        return ((cell[1] + 0.5) * self.cell_size, (cell[0] + 0.5) * self.cell_size)

    def cell_of(self, x: float, y: float) -> Cell:
        """The grid cell holding the point ``(x, y)`` (clamped into the map)."""
        row = min(max(math.floor(y / self.cell_size), 0), self.grid.rows - 1)
        col = min(max(math.floor(x / self.cell_size), 0), self.grid.cols - 1)
        return (row, col)

    # ---------------------------------------------------------------- functional API

    def reset(self, noise: Mapping[int, RobotNoise]) -> tuple[WorldState, tuple[Obs, ...]]:
        """The state at tick 0 (bodies at their start centres) and its observations."""
        if self._tick != 0:
            raise RuntimeError("World.reset on a world that has stepped; build a fresh World")
        state = WorldState(
            tick=0,
            time=0.0,
            robots=tuple(
                RobotState(id=r.id, cell=r.start, pose=(*self._round(self.centre(r.start)), 0.0))
                for r in self.robots
            ),
            doors=self._chain.advance(0.0) if self._chain else (),
        )
        if self.inputs is not None:
            state = dataclasses.replace(state, inputs=self.inputs.first(state.doors))
        return state, self.observe(state, noise)

    def step(
        self,
        state: WorldState,
        actions: Mapping[int, str],
        noise: Mapping[int, RobotNoise],
        *,
        fail: Collection[int] = (),
        serve: Mapping[int, Sequence[str]] | None = None,
    ) -> tuple[WorldState, tuple[Obs, ...]]:
        """Apply one command per live robot for one control period; the new state and its obs.

        ``fail`` lists robots declared failed now: they hold still from this tick on and need no
        action. Every other live robot needs an action in ACTIONS. Slip draws one uniform per
        live robot per tick from its motion generator, whatever the action, so the streams stay
        aligned across command sequences; with ``speed_noise`` > 0 one standard normal follows
        it, whatever the action too.
        """
        if state.tick != self._tick:
            raise RuntimeError(
                f"World.step got the state of tick {state.tick}; the world is at {self._tick}"
            )
        serve = serve or {}
        failed = {r.id for r in state.robots if r.failed} | set(fail)
        targets: dict[int, tuple[float, float]] = {}
        headings: dict[int, float] = {}
        slipping: set[int] = set()
        for r in state.robots:
            if r.id in failed:
                continue
            action = actions.get(r.id)
            if action not in ACTIONS:
                raise ValueError(f"robot {r.id}: action {action!r} is not one of {ACTIONS}")
            slipped = self._slipped(r, noise[r.id].motion)
            speed = self._speed(noise[r.id].motion) if self.speed_noise > 0 else 1.0
            if slipped:
                slipping.add(r.id)
            target = r.cell
            if action in MOVES and not slipped:
                dr, dc = MOVES[action]
                target = (r.cell[0] + dr, r.cell[1] + dc)
                headings[r.id] = HEADINGS[action]
            goal = self.centre(target)
            if speed < 1.0:
                # A slow move covers only this fraction of the way to the target centre; the
                # next period drives to the next centre from wherever the body stopped.
                x, y = self._bodies[r.id].position
                goal = (x + speed * (goal[0] - x), y + speed * (goal[1] - y))
            targets[r.id] = goal
        if self.doors:
            self._set_doors(state)
        for i in failed:
            body = self._bodies[i]
            if body.body_type != pymunk.Body.KINEMATIC:
                # Kinematic with zero velocity: infinite mass, nothing pushes it, it never moves.
                body.body_type = pymunk.Body.KINEMATIC
            body.velocity = (0.0, 0.0)
        self._run_controller(targets)
        self._tick += 1
        services = self._services(state, actions, serve, failed)
        served_by: dict[int, list[str]] = {}
        for service in services:
            for i in service.robots:
                served_by.setdefault(i, []).append(service.event)
        robots = []
        for r in state.robots:
            body = self._bodies[r.id]
            x, y = body.position
            cell = self.cell_of(x, y)
            if not self.grid.free[cell]:
                cell = r.cell  # cannot happen with the segment walls; keep the last free cell
            served = tuple(sorted(served_by.get(r.id, ())))
            robots.append(
                RobotState(
                    id=r.id,
                    cell=cell,
                    pose=(*self._round((x, y)), headings.get(r.id, r.pose[2])),
                    failed=r.id in failed,
                    served=served,
                    slipping=r.id in slipping,
                )
            )
        time = (state.tick + 1) * self.control_period
        doors = self._chain.advance(time / SECONDS_PER_MINUTE) if self._chain else ()
        inputs: tuple[str, ...] = ()
        if self.inputs is not None:
            # The game's robot is the scenario's one robot: its move drives the adversary.
            inputs = self.inputs.advance(state.robots[0].cell, robots[0].cell, doors)
        new = WorldState(
            tick=state.tick + 1,
            time=time,
            robots=tuple(robots),
            services=services,
            doors=doors,
            inputs=inputs,
        )
        return new, self.observe(new, noise)

    def _slipped(self, robot: RobotState, rng: np.random.Generator) -> bool:
        """Whether this period's move is lost: one uniform, a slip going on first."""
        u = rng.random()
        if robot.slipping and self.slip_ticks > 1.0:
            go_on = 1.0 - 1.0 / self.slip_ticks
            if u < go_on:
                return True
            u = (u - go_on) / (1.0 - go_on)  # the rest of the uniform decides a new slip
        return bool(u < self.slip)

    def _speed(self, rng: np.random.Generator) -> float:
        """This period's speed factor in [0, 1] (speed_noise > 0 only: one normal)."""
        return min(1.0, max(0.0, 1.0 + self.speed_noise * float(rng.standard_normal())))

    def _services(
        self,
        state: WorldState,
        actions: Mapping[int, str],
        serve: Mapping[int, Sequence[str]],
        failed: Collection[int],
    ) -> tuple[Service, ...]:
        """The requests served this period, from the cells robots stood in when they asked.

        A robot serves with action "serve" the events of its ``serve`` list that label its
        cell. An owned event counts once, only if every owner (none failed) asked for it from
        one cell; otherwise each asking robot serves it alone.
        """
        asks: dict[str, dict[int, Cell]] = {}
        for r in state.robots:
            if r.id in failed or actions.get(r.id) != "serve":
                continue
            here = self.grid.labels_at(r.cell)
            for event in sorted(set(serve.get(r.id, ()))):
                if event in here:
                    asks.setdefault(event, {})[r.id] = r.cell
        out: list[Service] = []
        owners = self.owners or {}
        for event, cells in asks.items():
            team = owners.get(event)
            if team is None:
                out.extend(Service(event=event, cell=c, robots=(i,)) for i, c in cells.items())
                continue
            team = tuple(sorted(team))
            at = {cells.get(i) for i in team}
            if len(at) == 1 and None not in at:
                out.append(Service(event=event, cell=cells[team[0]], robots=team))
        return tuple(sorted(out, key=lambda s: (s.robots[0], s.event)))

    def _run_controller(self, targets: Mapping[int, tuple[float, float]]) -> None:
        """Fixed-dt substeps driving every live body to its target centre.

        At ``replans`` evenly spaced substeps the controller sets each body's velocity to reach
        its target at the end of the period (capped at max_speed); in between, pymunk's solver
        alone changes it (contacts stop or deflect a body, zero elasticity). Chipmunk moves a body
        with its velocity before it looks for contacts, so an unobstructed body covers exactly
        ``velocity * remaining time``. Re-planning less often than every substep keeps the
        Python cost per tick low: every pymunk property access costs microseconds.
        """
        dt = self._dt
        n = self.physics.substeps
        every = n // self.physics.replans
        vmax = self._vmax
        step = self.space.step
        drive = [(self._bodies[i], tx, ty) for i, (tx, ty) in targets.items()]
        for k in range(n):
            if k % every == 0:
                remaining = (n - k) * dt
                for body, tx, ty in drive:
                    x, y = body.position
                    vx = (tx - x) / remaining
                    vy = (ty - y) / remaining
                    speed = math.hypot(vx, vy)
                    if speed > vmax:
                        vx *= vmax / speed
                        vy *= vmax / speed
                    body.velocity = (vx, vy)
            step(dt)

    def observe(self, state: WorldState, noise: Mapping[int, RobotNoise]) -> tuple[Obs, ...]:
        """One ``Obs`` per live robot (id order): pose, cell, readings, neighbours, failed."""
        cells = {r.id: r.cell for r in state.robots}
        failed = state.failed
        near = neighbours(cells, self._comm, failed)
        # Every robot sees every door: the DICE model's state holds all doors (docs/sim.md).
        doors = tuple(
            Door(cell=d.cells[0], open=bool(flag))
            for d, flag in zip(self.doors, state.doors, strict=True)
        )
        seen = self._seen(state)
        out = []
        # InputObs only in a [synth] world: every other world's Obs keep their bytes.
        cls, extra = (Obs, {}) if self.inputs is None else (InputObs, {"inputs": state.inputs})
        for r in state.robots:
            if r.failed:
                continue
            out.append(
                unchecked(
                    cls,
                    tick=state.tick,
                    robot=r.id,
                    pose=r.pose,
                    cell=r.cell,
                    readings=self.sensor.read(r.cell, noise[r.id].sensing),
                    neighbours=near[r.id],
                    served=r.served,
                    doors=doors,
                    failed=failed,
                    robots=seen[r.id],
                    **extra,
                )
            )
        return tuple(out)

    def _seen(self, state: WorldState) -> dict[int, tuple[Seen, ...]]:
        """Every robot's view of the bodies within two cells (failed ones too), id order.

        Two cells: every robot that could enter a cell next to this robot is that close, which
        is what the traffic rule needs. ``contact``: the bodies' centres are closer than two
        radii plus a little (pymunk's slop and the rounding of poses).
        """
        robots = state.robots
        out: dict[int, list[Seen]] = {r.id: [] for r in robots}
        if len(robots) < 2:
            return {i: () for i in out}
        cells = np.array([r.cell for r in robots], dtype=np.int64)
        xy = np.array([r.pose[:2] for r in robots], dtype=float)
        d2 = ((cells[:, None, :] - cells[None, :, :]) ** 2).sum(axis=2)
        touch = (2.0 * self.physics.radius + CONTACT_SLACK) * self.cell_size
        c2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(axis=2) < touch * touch
        near = d2 <= 4
        np.fill_diagonal(near, False)
        for a, b in zip(*np.nonzero(near), strict=True):
            other = robots[b]
            out[robots[a].id].append(
                unchecked(
                    Seen,
                    robot=int(other.id),
                    cell=(int(other.cell[0]), int(other.cell[1])),
                    contact=bool(c2[a, b]),
                )
            )
        return {i: tuple(v) for i, v in out.items()}

    @staticmethod
    def _round(xy: tuple[float, float]) -> tuple[float, float]:
        return (round(float(xy[0]), POSE_DIGITS), round(float(xy[1]), POSE_DIGITS))
