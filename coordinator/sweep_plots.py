"""Sweep statistics over seeds (mean, 95% t-interval) and PNG plots of metric vs parameter."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import stdtrit  # not scipy.stats: 1.4 s of imports for one quantile

from tlswarm.coordinator.sweep_metrics import METRICS

MAX_LINES = 6  # more combinations of the other parameters than this are pooled into one line


def t_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float, int]:
    """(mean, half-width of the two-sided t-interval, n); half-width 0 for a single value."""
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    n = len(arr)
    if n == 0:
        return math.nan, math.nan, 0
    mean = float(arr.mean())
    if n == 1:
        return mean, 0.0, 1
    sem = float(arr.std(ddof=1)) / math.sqrt(n)
    return mean, float(stdtrit(n - 1, 0.5 + level / 2)) * sem, n


def aggregate(rows: list[dict[str, Any]], swept: Sequence[str]) -> list[dict[str, Any]]:
    """One entry per combination of swept values: every metric's mean, ci95 and n over seeds."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        if row["status"] == "ok":
            groups.setdefault(tuple(row[p] for p in swept), []).append(row)
    out = []
    for combo, members in groups.items():
        entry: dict[str, Any] = dict(zip(swept, combo, strict=True))
        entry["seeds"] = len(members)
        for metric in METRICS:
            mean, half, n = t_interval([m[metric] for m in members])
            entry[metric] = None if n == 0 else {"mean": mean, "ci95": half, "n": n}
        out.append(entry)
    return out


def plot_sweep(
    rows: list[dict[str, Any]],
    grid: dict[str, tuple[Any, ...]],
    swept: Sequence[str],
    out_dir: Path,
    title: str,
) -> list[Path]:
    """``out_dir/METRIC-vs-PARAM.png`` for each metric with data and each swept parameter."""
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok or not swept:
        return []
    import matplotlib

    matplotlib.use("Agg")  # files only; never a display
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for param in swept:
        values = list(grid[param])
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
        xs = [float(v) for v in values] if numeric else list(range(len(values)))
        others = [p for p in swept if p != param]
        combos = sorted({tuple(r[p] for p in others) for r in ok}, key=repr)
        pooled = len(combos) > MAX_LINES
        if pooled:
            combos = [()]
        for metric, label in METRICS.items():
            if all(r[metric] is None for r in ok):
                continue
            fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
            for combo in combos:
                means, lows, highs, at = [], [], [], []
                for x, v in zip(xs, values, strict=True):
                    members = [
                        r
                        for r in ok
                        if r[param] == v and (pooled or tuple(r[p] for p in others) == combo)
                    ]
                    mean, half, n = t_interval([r[metric] for r in members])
                    if n:
                        at.append(x)
                        means.append(mean)
                        lows.append(mean - half)
                        highs.append(mean + half)
                if not at:
                    continue
                name = (
                    "all other points"
                    if pooled
                    else ", ".join(f"{p}={c}" for p, c in zip(others, combo, strict=True))
                )
                (line,) = ax.plot(at, means, marker="o", label=name or None)
                ax.fill_between(at, lows, highs, color=line.get_color(), alpha=0.2, linewidth=0)
            if numeric and min(xs) > 0 and max(xs) / min(xs) >= 8:
                ax.set_xscale("log", base=2)
            ax.set_xticks(xs)
            ax.set_xticklabels([str(v) for v in values])
            ax.set_xlabel(param)
            ax.set_ylabel(label)
            seeds = max(len({r["seed"] for r in ok}), 1)
            ax.set_title(f"{title}: mean ± 95% t-interval over {seeds} seeds", fontsize=9)
            ax.grid(True, alpha=0.3)
            if any(ax.get_legend_handles_labels()[1]):
                ax.legend(fontsize=7)
            fig.tight_layout()
            path = out_dir / f"{_slug(metric)}-vs-{_slug(param)}.png"
            fig.savefig(path)
            plt.close(fig)
            written.append(path)
    return written


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)
