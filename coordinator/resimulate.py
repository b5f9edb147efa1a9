"""Whole-swarm replay: re-run a logged scenario through the real processes and compare the logs."""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from tlswarm.coordinator.launch import RunConfig, RunResult, run
from tlswarm.logs.reader import RunLog, open_log
from tlswarm.logs.replay import Comparison, NotReplayable, ReplayPlan, compare_logs, not_replayable
from tlswarm.logs.replay import replay_plan as _replay_plan


@dataclass(frozen=True, kw_only=True)
class ReplayResult:
    comparison: Comparison
    replayed_log: Path | None  # kept only when asked for
    wall_s: float
    failures: tuple[str, ...]  # robots the *replay* lost (deadline misses on a loaded machine)

    def describe(self) -> str:
        text = self.comparison.describe()
        if not self.comparison.identical and self.failures:
            text += (
                "; note: in the replay " + "; ".join(self.failures) + " (a wall-clock deadline "
                "missed on a loaded machine, not necessarily non-determinism)"
            )
        return text


def resimulate(plan: ReplayPlan, log_path: Path, *, port: int | None = None) -> RunResult:
    """Run the plan's scenario through the real processes (router, recorder, sim, robots)."""
    with tempfile.TemporaryDirectory(prefix="tlswarm-replay-") as workdir:
        # RunConfig takes a path; the file is named after the run so a scenario without
        # [run] name gets the same name (the name defaults to the file's stem).
        scenario_path = Path(workdir) / f"{plan.name}.toml"
        scenario_path.write_text(plan.scenario_text, encoding="utf-8")
        config = RunConfig(
            scenario=str(scenario_path),
            seed=plan.seed,
            max_ticks=plan.max_ticks,
            run_id=plan.run_id,
            log_path=str(log_path),
            port=port,
            progress=False,
        )
        return run(config)


def replay(
    log: RunLog | str | Path, *, keep: str | Path | None = None, port: int | None = None
) -> ReplayResult:
    """Re-simulate a logged run and compare; raises ReplayError where that is meaningless."""
    if not isinstance(log, RunLog):
        log = open_log(log, warn=False)
    reason = not_replayable(log)
    if reason is not None:
        raise NotReplayable(reason)
    plan = _replay_plan(log)
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="tlswarm-replay-log-") as tmp:
        out = Path(tmp) / "replay.mcap" if keep is None else Path(keep)
        result = resimulate(plan, out, port=port)
        replayed = open_log(out, warn=False)
        note = ""
        if plan.last_tick is not None:
            note = f"up to the cut: ticks 0-{plan.last_tick} of a log cut short"
        comparison = compare_logs(log, replayed, last_tick=plan.last_tick, note=note)
    failures = tuple(f"robot {i} failed: {why}" for i, why in sorted(result.failed_robots.items()))
    return ReplayResult(
        comparison=comparison,
        replayed_log=None if keep is None else out,
        wall_s=time.monotonic() - started,
        failures=failures,
    )
