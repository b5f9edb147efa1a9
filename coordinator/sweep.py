"""Run a sweep: every point a real `tlswarm run` subprocess, journalled, resumable, tabulated."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import psutil

from tlswarm.coordinator.forked import robot_index
from tlswarm.coordinator.sweep_metrics import (
    FACTS,
    METRICS,
    memory_sidecar,
    point_metrics,
    read_sidecar,
)
from tlswarm.coordinator.sweep_plots import aggregate, plot_sweep
from tlswarm.coordinator.sweep_spec import Point, SweepError, SweepSpec
from tlswarm.core.errors import TlswarmError
from tlswarm.core.signals import routed_signals
from tlswarm.logs.reader import open_log

JOURNAL = "journal.jsonl"
STOP_GRACE_S = 20.0  # a stopped run closes its log in a few seconds; then it is killed
SAMPLE_S = 0.1  # robot memory sampling period (forked robots of a short run live well under 1 s)


def default_jobs() -> int:
    """Concurrent runs that fit the machine: each run is several busy processes."""
    return max(1, (os.cpu_count() or 1) // 2)


@dataclass(frozen=True, kw_only=True)
class SweepOptions:
    out_dir: Path
    jobs: int
    retry_failed: bool = False
    plots: bool = True
    grace_s: float = STOP_GRACE_S


@dataclass(frozen=True, kw_only=True)
class SweepResult:
    out_dir: Path
    rows: tuple[dict[str, Any], ...]
    total: int
    ran: int
    skipped: int
    failed: int
    interrupted: bool
    csv: Path
    json: Path
    plots: tuple[Path, ...]


@dataclass
class _Running:
    point: Point
    proc: subprocess.Popen[bytes]
    started: float
    log: Path
    stdout: Path
    stderr: Path
    deadline: float
    peaks: dict[int, int] = field(default_factory=dict)
    stop_sent: float | None = None
    reason: str | None = None  # "timeout" or "interrupt" once the sweep stopped it


def read_journal(path: Path) -> dict[str, dict[str, Any]]:
    """Point key -> its latest journal record; a line torn by a crash is ignored."""
    records: dict[str, dict[str, Any]] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        return records
    for line in lines:
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict) and isinstance(record.get("key"), str):
            records[record["key"]] = record
    return records


def run_sweep(
    spec: SweepSpec,
    options: SweepOptions,
    *,
    report: Callable[[str], None] | None = None,
) -> SweepResult:
    """Run every point not already in the journal; write the tables and plots; never raise for
    a failed point (it is recorded). SIGINT/SIGTERM stop the running points cleanly."""
    say = report or (lambda text: print(text, file=sys.stderr, flush=True))
    out = options.out_dir
    for sub in ("points", "logs"):
        try:
            (out / sub).mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise SweepError(f"--out {out}: cannot create {out / sub} ({error.strerror})") from None
    journal_path = out / JOURNAL
    pending, stale = _pending(spec, read_journal(journal_path), options.retry_failed)
    total = len(spec.points)
    skipped = total - len(pending)
    say(
        f"sweep {spec.name}: {total // len(spec.seeds)} points x {len(spec.seeds)} seeds = "
        f"{total} runs; {skipped} already done, {len(pending)} to run, {options.jobs} at a time"
        + (f" ({stale} rerun: their scenario changed)" if stale else "")
    )
    stop: list[str] = []
    with contextlib.ExitStack() as stack:
        stack.enter_context(routed_signals(lambda signum, _frame: stop.append(_name(signum))))
        running = stack.enter_context(_Runs())
        ran = _run_points(spec, options, pending, running, stop, journal_path, say)
    rows = table_rows(spec, read_journal(journal_path))
    csv_path, json_path = write_tables(spec, rows, out)
    plots = (
        plot_sweep(rows, spec.grid, spec.swept, out / "plots", spec.name) if options.plots else []
    )
    return SweepResult(
        out_dir=out,
        rows=tuple(rows),
        total=total,
        ran=ran,
        skipped=skipped,
        failed=sum(r["status"] != "ok" for r in rows),
        interrupted=bool(stop),
        csv=csv_path,
        json=json_path,
        plots=tuple(plots),
    )


def _name(signum: int) -> str:
    return signal.Signals(signum).name


def _pending(
    spec: SweepSpec, done: dict[str, dict[str, Any]], retry_failed: bool
) -> tuple[list[Point], int]:
    """The points to run (not in the journal, or failed and retried, or stale) and how many of
    them are stale: same parameters, but the base scenario changed."""
    pending: list[Point] = []
    stale = 0
    for point in spec.points:
        record = done.get(point.key)
        if record is not None and record.get("scenario_sha") != point.scenario_sha:
            stale += 1
        elif record is not None and not (retry_failed and record["status"] != "ok"):
            continue
        pending.append(point)
    return pending, stale


class _Runs:
    """The points running now, and the thread that samples their robots' memory.

    As a context manager: on the way out the sampler is stopped and joined, and any run still
    going (only after an unexpected error) is killed by its Popen and reaped.
    """

    def __init__(self) -> None:
        self.items: dict[str, _Running] = {}
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._sampler = threading.Thread(
            target=_sample_memory, args=(self.items, self.lock, self._stop), name="memory"
        )
        self._sampler.daemon = True

    def __enter__(self) -> _Runs:
        self._sampler.start()
        return self

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _value: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        self._stop.set()
        self._sampler.join(timeout=5)
        for item in self.items.values():
            with contextlib.suppress(ProcessLookupError):
                item.proc.kill()
            item.proc.wait()

    def add(self, item: _Running) -> None:
        with self.lock:
            self.items[item.point.key] = item

    def remove(self, key: str) -> None:
        with self.lock:
            del self.items[key]


def _run_points(
    spec: SweepSpec,
    options: SweepOptions,
    pending: list[Point],
    running: _Runs,
    stop: list[str],
    journal_path: Path,
    say: Callable[[str], None],
) -> int:
    """Keep ``options.jobs`` points running until every pending one is done (or a stop is
    asked); each result goes to the journal as it comes. Returns how many points ran."""
    started = time.monotonic()
    ran = 0
    queue = list(pending)
    while queue or running.items:
        if stop and queue:
            queue.clear()
        while queue and len(running.items) < options.jobs:
            running.add(_start(queue.pop(0), options.out_dir, spec.timeout_s))
        time.sleep(0.2)
        now = time.monotonic()
        for key, item in list(running.items.items()):
            _nudge(item, stop, now, options.grace_s)
            if item.proc.poll() is None:
                continue
            running.remove(key)
            record = _finish(item, spec.timeout_s)
            if record is None:
                continue  # interrupted by us: not a result, it runs again on resume
            _append(journal_path, record)
            ran += 1
            say(_progress(spec, item, record, ran, len(pending), now - started))
    return ran


def _nudge(item: _Running, stop: list[str], now: float, grace_s: float) -> None:
    """Stop a run on a sweep stop or past its deadline (SIGINT), kill it after the grace."""
    if stop and item.stop_sent is None:
        _signal(item, signal.SIGINT, "interrupt", now)
    elif item.stop_sent is None and now > item.deadline:
        _signal(item, signal.SIGINT, "timeout", now)
    elif item.stop_sent is not None and now - item.stop_sent > grace_s:
        with contextlib.suppress(ProcessLookupError):
            item.proc.kill()  # our own child, by its Popen; its robots follow it


def _start(point: Point, out: Path, timeout_s: float) -> _Running:
    scenario = out / "points" / f"{point.key}.toml"
    scenario.write_text(point.scenario, encoding="utf-8")
    log = out / "logs" / f"{point.key}.mcap"
    if log.is_file():
        log.unlink()  # left by an interrupted attempt
    stdout, stderr = log.with_suffix(".out.json"), log.with_suffix(".stderr")
    cmd = [sys.executable, "-m", "tlswarm.coordinator", "run", str(scenario)]
    cmd += ["--log", str(log), "--json", "--quiet"]
    with open(stdout, "wb") as fout, open(stderr, "wb") as ferr:
        # Its own session: a Ctrl-C on the terminal reaches the sweep only, which then stops
        # each run in order so that every log is closed properly.
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=fout, stderr=ferr, start_new_session=True
        )
    now = time.monotonic()
    return _Running(
        point=point,
        proc=proc,
        started=now,
        log=log,
        stdout=stdout,
        stderr=stderr,
        deadline=now + timeout_s,
    )


def _signal(item: _Running, sig: int, reason: str, now: float) -> None:
    item.reason, item.stop_sent = reason, now
    with contextlib.suppress(ProcessLookupError):
        item.proc.send_signal(sig)


def _sample_memory(
    running: dict[str, _Running], lock: threading.Lock, stop: threading.Event
) -> None:
    """Peak resident memory of each running point's robot processes (psutil, every SAMPLE_S)."""
    while not stop.wait(SAMPLE_S):
        with lock:
            items = list(running.values())
        for item in items:
            try:
                children = psutil.Process(item.proc.pid).children(recursive=True)
            except psutil.Error:
                continue
            for child in children:
                robot = robot_index(child)  # forked robots by name, spawned ones by --robot
                if robot is None:
                    continue
                try:
                    rss = child.memory_info().rss
                except psutil.Error:
                    continue
                item.peaks[robot] = max(item.peaks.get(robot, 0), rss)


def _finish(item: _Running, timeout_s: float) -> dict[str, Any] | None:
    if item.reason == "interrupt":
        return None
    point, code = item.point, item.proc.returncode
    wall = round(time.monotonic() - item.started, 3)
    sidecar = memory_sidecar(item.log)
    sidecar.write_text(
        json.dumps(
            {
                "method": f"psutil RSS of the robot processes, sampled every {SAMPLE_S} s",
                "robots": {str(k): v for k, v in sorted(item.peaks.items())},
            },
            sort_keys=True,
        )
    )
    record: dict[str, Any] = {
        "key": point.key,
        "index": point.index,
        "seed": point.seed,
        "params": point.params,
        "scenario_sha": point.scenario_sha,
        "exit_code": code,
        "wall_s": wall,
        "log": str(item.log),
        "status": "failed",
        "error": None,
        "metrics": None,
    }
    if item.reason == "timeout":
        record["error"] = f"timed out after {timeout_s:g} s (stopped; log kept)"
    elif code not in (0, 1):
        record["error"] = _error_text(item.stderr, code)
    else:
        try:
            log = open_log(item.log, warn=False)
            record["metrics"] = point_metrics(log, read_sidecar(sidecar))
            record["status"] = "ok"
        except TlswarmError as error:
            record["error"] = f"log unreadable: {error}"
    return record


def _error_text(stderr: Path, code: int) -> str:
    try:
        lines = [ln.strip() for ln in stderr.read_text(errors="replace").splitlines()]
    except OSError:
        lines = []
    lines = [ln for ln in lines if ln]
    ours = [ln for ln in lines if ln.startswith("tlswarm run:")]
    text = (ours or lines or [""])[-1]
    how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
    return (f"{how}: {text}" if text else how)[:500]


def _append(path: Path, record: dict[str, Any]) -> None:
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(record, sort_keys=True) + "\n")
        f.flush()
        os.fsync(f.fileno())  # a result once reported must survive a crash of the sweep


def _progress(
    spec: SweepSpec, item: _Running, record: dict[str, Any], n: int, of: int, elapsed: float
) -> str:
    point = item.point
    if record["status"] == "ok":
        m = record["metrics"]
        if m["ticks_to_satisfaction"] is not None:
            what = f"satisfied at tick {m['ticks_to_satisfaction']}"
        elif m.get("jam"):
            what = f"jammed after {m['ticks']} ticks ({m['jam']})"
        else:
            what = f"{m['outcome']} after {m['ticks']} ticks"
    else:
        what = f"FAILED: {record['error']}"
    left = of - n
    eta = "" if left == 0 else f"; ETA {_duration(elapsed / n * left)}"
    return (
        f"[{n}/{of}] {point.label(spec.swept)} seed={point.seed}: {what} "
        f"({record['wall_s']:.1f} s){eta}"
    )


def _duration(seconds: float) -> str:
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds}s"
    if seconds < 3600:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"


def columns(spec: SweepSpec) -> list[str]:
    return [
        "key",
        "index",
        "seed",
        *spec.grid,
        "status",
        "error",
        *FACTS,
        *METRICS,
        "exit_code",
        "wall_s",
        "log",
    ]


def table_rows(spec: SweepSpec, records: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The tidy table: one row per point x seed that has a result, in grid order."""
    rows = []
    for point in spec.points:
        record = records.get(point.key)
        if record is None or record.get("scenario_sha") != point.scenario_sha:
            continue
        metrics = record.get("metrics") or {}
        row: dict[str, Any] = {"key": point.key, "index": point.index, "seed": point.seed}
        row.update(point.params)
        row["status"] = record["status"]
        row["error"] = record.get("error")
        for name in (*FACTS, *METRICS):
            row[name] = metrics.get(name)
        row["exit_code"] = record.get("exit_code")
        row["wall_s"] = record.get("wall_s")
        row["log"] = record.get("log")
        rows.append(row)
    return rows


def write_tables(spec: SweepSpec, rows: list[dict[str, Any]], out: Path) -> tuple[Path, Path]:
    cols = columns(spec)
    csv_path, json_path = out / "results.csv", out / "results.json"
    with open(csv_path, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=cols)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: "" if row.get(k) is None else row.get(k) for k in cols})
    document = {
        "sweep": spec.name,
        "source": spec.source,
        "parameters": {k: list(v) for k, v in spec.grid.items()},
        "swept": list(spec.swept),
        "seeds": list(spec.seeds),
        "metrics": METRICS,
        "columns": cols,
        "rows": rows,
        "summary": aggregate(rows, spec.swept),
    }
    json_path.write_text(json.dumps(_finite(document), indent=1, allow_nan=False))
    return csv_path, json_path


def _finite(value: Any) -> Any:
    """Strict JSON: an infinite parameter (comm_range = inf) is written as the string "inf"."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value
