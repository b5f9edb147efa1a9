"""A rerun recording (.rrd) of a tlswarm log: map, knowledge, robots, plans, DFA states, events."""

from __future__ import annotations

import datetime as dt
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.errors import TlswarmError
from tlswarm.logs.reader import RunLog
from tlswarm.logs.rrd_normal import normalise

APP_ID = "tlswarm"
UNKNOWN, FREE, WALL = 0, 1, 2  # class ids of the map images; labels are 3, 4, ...
_BASE_CLASSES = ((UNKNOWN, "unknown", (60, 60, 60)), (FREE, "free", (235, 235, 235)),
                 (WALL, "wall", (20, 20, 20)))  # fmt: skip
_LABEL_COLOURS = ((230, 159, 0), (86, 180, 233), (0, 158, 115), (240, 228, 66),
                  (0, 114, 178), (213, 94, 0), (204, 121, 167), (120, 80, 200))  # fmt: skip
_ROBOT_COLOURS = ((228, 26, 28), (55, 126, 184), (77, 175, 74), (152, 78, 163),
                  (255, 127, 0), (166, 86, 40), (247, 129, 191), (0, 170, 170))  # fmt: skip


class ViewError(TlswarmError):
    """The log cannot be turned into a recording, or rerun is missing (exit 2)."""


def _import_rerun() -> tuple[Any, Any]:
    """rerun and its blueprint module; rerun is the optional ``viz`` extra."""
    # The export writes no footer on purpose (rrd_normal): rerun's warning about it is noise
    # on the command line (read when rerun is first imported; a user's RUST_LOG wins).
    os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError:
        raise ViewError(
            "the rerun SDK is not installed; install it with: pip install 'tlswarm[viz]'"
        ) from None
    return rr, rrb


@dataclass
class ExportStats:
    """What was written: counts for the caller's summary line."""

    path: Path
    ticks: int = 0
    messages: int = 0
    entities: set[str] = field(default_factory=set)
    bytes: int = 0
    wall_s: float = 0.0

    def describe(self) -> str:
        return (
            f"wrote {self.path} ({self.ticks} ticks, {self.messages} messages, "
            f"{len(self.entities)} entities, {self.bytes} bytes)"
        )


def _robot_colour(robot: int) -> tuple[int, int, int]:
    return _ROBOT_COLOURS[robot % len(_ROBOT_COLOURS)]


def _centre(cell: Any) -> list[float]:
    """The centre of cell [row, col] in image coordinates (x = col, y = row, y downwards)."""
    return [float(cell[1]) + 0.5, float(cell[0]) + 0.5]


class _Exporter:
    def __init__(self, rr: Any, rec: Any, log: RunLog) -> None:
        self.rr = rr
        self.rec = rec
        self.log = log
        self.stats = ExportStats(path=Path())
        scenario = parse_scenario(log.scenario, source=f"{log.path} (scenario)")
        self.scenario = scenario
        self.cell_size = float(scenario.cell_size) or 1.0
        self.period = float(scenario.control_period)
        names = sorted({p for row in scenario.grid.labels for cell in row for p in cell})
        self.label_class = {name: 3 + i for i, name in enumerate(names)}
        self.shape = scenario.grid.shape
        self.known: dict[int, np.ndarray] = {}
        self.team = np.zeros(self.shape, dtype=np.uint8)
        self.shares: dict[tuple[int, int], list[dict[str, Any]]] = {}
        self.last_cell: dict[int, list[float]] = {}
        self.outcome: dict[int, str] = {}

    # --- helpers -------------------------------------------------------------------------
    def emit(self, path: str, *archetypes: Any, static: bool = False) -> None:
        self.rec.log(path, *archetypes, static=static)
        self.stats.entities.add(path)

    def cls_of(self, reading: dict[str, Any]) -> int:
        if not reading["free"]:
            return WALL
        labels = reading["labels"]
        return self.label_class.get(sorted(labels)[0], FREE) if labels else FREE

    def text(self, text: str, level: str = "INFO") -> None:
        self.emit("events", self.rr.TextLog(text, level=level))

    # --- static content ------------------------------------------------------------------
    def statics(self) -> None:
        rr = self.rr
        classes = [rr.AnnotationInfo(id=i, label=name, color=c) for i, name, c in _BASE_CLASSES]
        for name, i in self.label_class.items():
            colour = _LABEL_COLOURS[(i - 3) % len(_LABEL_COLOURS)]
            classes.append(rr.AnnotationInfo(id=i, label=name, color=colour))
        self.emit("world", rr.AnnotationContext(classes), static=True)
        grid = self.scenario.grid
        truth = np.where(grid.free, FREE, WALL).astype(np.uint8)
        for (r, c), names in np.ndenumerate(grid.labels):
            if names:
                truth[r, c] = self.label_class[sorted(names)[0]]
        self.emit("world/map", rr.SegmentationImage(truth, draw_order=-10.0), static=True)
        for spec in self.scenario.robots:
            self.emit(
                f"robots/{spec.id}/task",
                rr.TextDocument(f"robot {spec.id}: {spec.task or '(team task)'}"),
                static=True,
            )

    # --- per message -----------------------------------------------------------------------
    def obs(self, msg: dict[str, Any]) -> None:
        rr, i = self.rr, msg["robot"]
        colour = _robot_colour(i)
        pos = [msg["pose"][0] / self.cell_size, msg["pose"][1] / self.cell_size]
        self.emit(
            f"world/robots/{i}",
            rr.Points2D([pos], radii=0.35, colors=[colour], labels=[str(i)], draw_order=10.0),
        )
        previous = self.last_cell.get(i)
        if previous is not None and previous != pos:
            # One segment per tick; the trajectories view shows every tick up to the cursor.
            self.emit(
                f"world/trails/{i}",
                rr.LineStrips2D([[previous, pos]], colors=[colour], radii=0.06),
            )
        self.last_cell[i] = pos
        readings = msg["readings"]
        if readings:
            cls = [self.cls_of(r) for r in readings]
            self.emit(
                f"world/robots/{i}/readings",
                rr.Points2D(
                    [_centre(r["cell"]) for r in readings],
                    radii=0.15,
                    class_ids=cls,
                    draw_order=5.0,
                ),
            )
        # What the robot knows: its own readings and the shares of tick k-1 it was sent, in the
        # order the mind applies them (heard first, by robot id; own readings win).
        known = self.known.setdefault(i, np.zeros(self.shape, dtype=np.uint8))
        before = known.copy()
        heard = sorted(j for j in msg["neighbours"] if j != i)
        for j in heard:
            for reading in self.shares.get((msg["tick"] - 1, j), ()):
                self._apply(known, reading)
        for reading in readings:
            self._apply(known, reading)
        if msg["tick"] == 0 or not np.array_equal(before, known):
            self.emit(f"world/known/{i}", rr.SegmentationImage(known, draw_order=-5.0))
            team_before = self.team.copy()
            np.maximum(self.team, known, out=self.team, where=self.team == UNKNOWN)
            if msg["tick"] == 0 or not np.array_equal(team_before, self.team):
                self.emit("world/known/team", rr.SegmentationImage(self.team, draw_order=-5.0))

    def _apply(self, known: np.ndarray, reading: dict[str, Any]) -> None:
        r, c = reading["cell"]
        if 0 <= r < known.shape[0] and 0 <= c < known.shape[1]:
            known[r, c] = self.cls_of(reading)

    def share(self, msg: dict[str, Any]) -> None:
        self.shares[(msg["tick"], msg["robot"])] = msg["cells"]
        for key in [k for k in self.shares if k[0] < msg["tick"] - 1]:
            del self.shares[key]

    def status(self, msg: dict[str, Any]) -> None:
        rr, i = self.rr, msg["robot"]
        colour = _robot_colour(i)
        plan = [_centre(c) for c in msg["plan"]]
        if len(plan) > 1:
            self.emit(
                f"world/robots/{i}/plan",
                rr.LineStrips2D([plan], colors=[colour], radii=0.1, draw_order=8.0),
            )
        else:
            self.emit(f"world/robots/{i}/plan", rr.Clear(recursive=False))
        if msg["frontier"] is not None:
            self.emit(
                f"world/robots/{i}/frontier",
                rr.Points2D(
                    [_centre(msg["frontier"])],
                    radii=0.3,
                    colors=[colour],
                    labels=[f"frontier {i}"],
                    draw_order=9.0,
                ),
            )
        else:
            self.emit(f"world/robots/{i}/frontier", rr.Clear(recursive=False))
        self.emit(f"robots/{i}/dfa_state", rr.Scalars([float(msg["dfa_state"])]))
        self.emit(f"robots/{i}/planning_ms", rr.Scalars([float(msg["wall_planning_ms"])]))
        outcome = msg["outcome"]
        if self.outcome.get(i) != outcome:
            self.outcome[i] = outcome
            if outcome != "running":
                level = "INFO" if outcome == "satisfied" else "WARN"
                why = f": {msg['reason']}" if msg["reason"] else ""
                self.text(f"robot {i} {outcome} at tick {msg['tick']}{why}", level)

    def event(self, msg: dict[str, Any]) -> None:
        kind = msg["kind"]
        who = f"robot {msg['robot']} " if msg["robot"] is not None else ""
        level = "WARN" if "fail" in kind else "INFO"
        text = {"end": f"run ended at tick {msg['tick']}: {msg['detail']}"}.get(
            kind, f"{who}{kind} at tick {msg['tick']}: {msg['detail']}"
        )
        self.text(text, level)

    def control(self, msg: dict[str, Any]) -> None:
        if msg["action"] == "stop":
            self.text(f"stop at tick {msg['tick']}: {msg['reason']}", "WARN")

    # --- the whole log ---------------------------------------------------------------------
    def run(self) -> None:
        self.statics()
        handlers = {
            "obs": self.obs,
            "share": self.share,
            "status": self.status,
            "event": self.event,
            "control": self.control,
        }
        kind_of = {}
        for topic in self.log.channels:
            channel = topic.rsplit("/", 1)[-1]
            kind_of[topic] = handlers.get(channel)
        current = None
        # Shares of tick k are needed by Obs(k+1), which sorts after them (tick order first).
        for item in self.log.messages(decode="dict"):
            handler = kind_of.get(item.topic)
            self.stats.messages += 1
            if handler is None:
                continue
            if item.tick != current:
                current = item.tick
                self.rec.set_time("tick", sequence=item.tick)
                self.rec.set_time("sim_time", duration=item.tick * self.period)
            handler(item.message)
        self.stats.ticks = self.log.ticks
        if not self.log.complete:
            self.rec.set_time("tick", sequence=self.log.ticks)
            self.text(self.log.warning or "log cut short", "WARN")


def blueprint(rrb: Any, robots: tuple[int, ...]) -> Any:
    """Views: the world now, the trajectories so far, each robot's knowledge, plots, events."""
    per_robot = [
        rrb.Spatial2DView(
            name=f"robot {i} knows",
            origin="world",
            contents=[f"world/known/{i}", f"world/robots/{i}/**"],
        )
        for i in robots[:8]
    ]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    name="world",
                    origin="world",
                    contents=["world/map", "world/robots/**"],
                ),
                rrb.Spatial2DView(
                    name="trajectories",
                    origin="world",
                    contents=["world/map", "world/trails/**"],
                    time_ranges=rrb.VisibleTimeRange(
                        "tick",
                        start=rrb.TimeRangeBoundary.infinite(),
                        end=rrb.TimeRangeBoundary.cursor_relative(),
                    ),
                ),
                rrb.Spatial2DView(
                    name="team knowledge",
                    origin="world",
                    contents=["world/known/team", "world/robots/**"],
                ),
            ),
            rrb.Horizontal(*per_robot) if per_robot else rrb.Horizontal(),
            rrb.Horizontal(
                rrb.TimeSeriesView(
                    name="DFA states", origin="robots", contents="robots/*/dfa_state"
                ),
                rrb.TimeSeriesView(
                    name="planning ms", origin="robots", contents="robots/*/planning_ms"
                ),
                rrb.TextLogView(name="events", origin="events"),
            ),
        ),
        collapse_panels=False,
    )


def export_rerun(log: RunLog, out: str | Path) -> ExportStats:
    """Write ``log`` as a rerun recording to ``out`` (offline: no viewer is spawned)."""
    if not log.scenario:
        raise ViewError(
            f"{log.path}: the log has no scenario text (it was cut before its Meta message); "
            "there is no map to draw"
        )
    rr, rrb = _import_rerun()
    out = Path(out)
    # A missing folder is a typo more often than a wish: refused, not created (issue 19).
    if not out.parent.is_dir():
        what = "is not a folder" if out.parent.exists() else "does not exist"
        raise ViewError(f"cannot write {out}: the folder {out.parent} {what}")
    if out.is_dir():
        raise ViewError(f"cannot write {out}: it is a folder", expected="a file path, RUN.rrd")
    try:
        with open(out, "wb"):
            pass  # a clear error for an unwritable path before rerun's own
    except OSError as error:
        raise ViewError(f"cannot write {out}: {error.strerror}") from None
    started = time.monotonic()
    # Reproducible bytes (docs/replay.md): the recording id is the run's; no properties (they
    # carry the wall-clock start time) but the name; chunks cut by row and byte counts only,
    # never by the batcher's clock; no footer (its byte offsets would not survive the rewrite);
    # then rrd_normal replaces rerun's time-based row and chunk ids by ranks.
    recording_id = log.run_id or log.path.stem
    batching = rr.ChunkBatcherConfig(
        flush_tick=dt.timedelta(days=365), flush_num_bytes=1 << 20, flush_num_rows=4096
    )
    rec = rr.RecordingStream(
        APP_ID, recording_id=recording_id, send_properties=False, batcher_config=batching
    )
    # Only the simulated timelines: a wall-clock log_time would make two exports differ.
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(out, default_blueprint=blueprint(rrb, log.robots), write_footer=False)
    rec.send_recording_name(recording_id)
    exporter = _Exporter(rr, rec, log)
    try:
        exporter.run()
    finally:
        rec.flush()
        rec.disconnect()
    normalise(out, recording_id)
    stats = exporter.stats
    stats.path = out
    stats.bytes = out.stat().st_size
    stats.wall_s = time.monotonic() - started
    return stats
