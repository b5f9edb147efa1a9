"""A sweep point's metrics, read from its MCAP log (and its memory sidecar), never the runner."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from tlswarm.coordinator.summary import summarise
from tlswarm.logs.reader import RunLog

# Metric -> axis label, in table and plot order. Every value is a number or None.
METRICS: dict[str, str] = {
    "satisfied": "fraction of runs satisfied",
    "jammed": "fraction of runs jammed",
    "ticks": "ticks run",
    "ticks_to_satisfaction": "ticks to satisfaction",
    "wall_to_satisfaction_s": "wall time to satisfaction (s)",
    "ticks_per_s": "ticks per second",
    "messages_per_tick": "messages per tick",
    "bytes_per_tick": "payload bytes per tick",
    "planning_p50_ms": "planning time p50 (ms)",
    "planning_p99_ms": "planning time p99 (ms)",
    "rss_peak_mb": "peak memory per robot, max (MB)",
    "rss_mean_mb": "peak memory per robot, mean (MB)",
}
# Facts about the run that are not plotted.
FACTS = ("outcome", "jam", "robots", "robots_satisfied", "robots_failed", "log_complete")


def memory_sidecar(log_path: Path) -> Path:
    """Where the sweep writes a point's sampled robot memory: next to its log."""
    return log_path.with_suffix(".mem.json")


def point_metrics(log: RunLog, memory: dict[str, Any] | None = None) -> dict[str, Any]:
    """Outcome, time to satisfaction, rates, traffic and planning time of one logged run.

    ``memory`` is the sidecar's content (peak RSS in bytes per robot, sampled while the run
    went on): memory is not in the log.
    """
    summary = summarise(log)
    satisfied = summary.outcome == "satisfied"
    clock: dict[int, int] = {}
    for item in log.messages(log.topics("clock"), decode="dict"):
        clock.setdefault(item.message["tick"], item.publish_time)
    planning = [
        float(item.message.get("wall_planning_ms", 0.0))
        for item in log.messages(log.topics("status"), decode="dict")
    ]
    ticks_to_sat = max((r.ticks for r in summary.robots), default=None) if satisfied else None
    wall_to_sat = None
    if ticks_to_sat is not None and clock:
        first = clock[min(clock)]
        # The tick at which the last robot decided, or the nearest logged clock after it.
        later = [t for t in clock if t >= ticks_to_sat]
        if later:
            wall_to_sat = round((clock[min(later)] - first) / 1e9, 6)
    ticks_per_s = None
    if len(clock) >= 2:
        span = (clock[max(clock)] - clock[min(clock)]) / 1e9
        ticks_per_s = round((max(clock) - min(clock)) / span, 3) if span > 0 else None
    n_ticks = max(1, log.ticks)
    peaks = [int(v) for v in (memory or {}).get("robots", {}).values()]
    return {
        "outcome": summary.outcome,
        # The jammed robots and their cells (sim/jam.py's text), None unless the run jammed.
        "jam": None if summary.jam is None else summary.jam.detail(),
        "robots": len(summary.robots),
        "robots_satisfied": sum(r.outcome == "satisfied" for r in summary.robots),
        "robots_failed": sum(r.outcome == "failed" for r in summary.robots),
        "log_complete": log.complete,
        "satisfied": 1.0 if satisfied else 0.0,
        "jammed": 1.0 if summary.outcome == "jammed" else 0.0,
        "ticks": summary.ticks,
        "ticks_to_satisfaction": ticks_to_sat,
        "wall_to_satisfaction_s": wall_to_sat,
        "ticks_per_s": ticks_per_s,
        "messages_per_tick": round(len(log.records) / n_ticks, 3),
        "bytes_per_tick": round(sum(len(r.data) for r in log.records) / n_ticks, 1),
        "planning_p50_ms": _pct(planning, 50),
        "planning_p99_ms": _pct(planning, 99),
        "rss_peak_mb": round(max(peaks) / 2**20, 1) if peaks else None,
        "rss_mean_mb": round(float(np.mean(peaks)) / 2**20, 1) if peaks else None,
    }


def read_sidecar(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 3) if values else None
