"""Determinism checker: run a scenario twice through the real processes and compare the logs."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
import time
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tlswarm.agents.scenario import load_scenario
from tlswarm.coordinator.launch import RunConfig, run
from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import exit_code
from tlswarm.logs.reader import open_log
from tlswarm.logs.replay import Comparison, compare_logs, not_replayable


@dataclass(frozen=True, kw_only=True)
class DeterminismReport:
    """Two runs of one scenario (same seed, same run id) and how their logs compare."""

    scenario: str
    seed: int
    max_ticks: int
    comparison: Comparison
    wall_s: tuple[float, float]
    problem: str | None  # a run that cannot count (a robot failed or was stopped)
    logs: tuple[Path, Path] | None  # kept only when asked for

    @property
    def identical(self) -> bool:
        return self.problem is None and self.comparison.identical

    def describe(self) -> str:
        if self.problem is not None:
            return f"inconclusive: {self.problem}"
        return self.comparison.describe()

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "seed": self.seed,
            "max_ticks": self.max_ticks,
            "identical": self.identical,
            "problem": self.problem,
            "comparison": self.comparison.to_json(),
            "wall_s": list(self.wall_s),
            "logs": None if self.logs is None else [str(p) for p in self.logs],
        }


def check_determinism(
    scenario: str | Path,
    *,
    seed: int | None = None,
    max_ticks: int | None = None,
    keep: str | Path | None = None,
) -> DeterminismReport:
    """Run ``scenario`` twice with one seed and one run id; compare every payload.

    Both runs use the same run id so that every key (and the Meta payload) lines up; each gets
    its own router on a free port, one after the other. With ``keep`` (a directory), the two
    logs are left there as ``first.mcap`` and ``second.mcap``.
    """
    parsed = load_scenario(scenario).with_overrides(seed=seed, max_ticks=max_ticks)
    run_id = f"{parsed.name}-det-{uuid.uuid4().hex[:8]}"
    with contextlib.ExitStack() as stack:
        folder = _folder(stack, keep)
        paths = (folder / "first.mcap", folder / "second.mcap")
        walls = []
        for path in paths:
            started = time.monotonic()
            run(
                RunConfig(
                    scenario=str(scenario),
                    seed=parsed.seed,
                    max_ticks=parsed.max_ticks,
                    run_id=run_id,
                    log_path=str(path),
                    progress=False,
                )
            )
            walls.append(time.monotonic() - started)
        first, second = (open_log(p, warn=False) for p in paths)
        problem = None
        for label, log in (("first run", first), ("second run", second)):
            why = not_replayable(log)
            if why is not None:
                problem = f"{label}: {why}"
                break
        return DeterminismReport(
            scenario=str(scenario),
            seed=parsed.seed,
            max_ticks=parsed.max_ticks,
            comparison=compare_logs(first, second),
            wall_s=(walls[0], walls[1]),
            problem=problem,
            logs=paths if keep is not None else None,
        )


def _folder(stack: contextlib.ExitStack, keep: str | Path | None) -> Path:
    """``keep`` (made if needed), or a temporary folder that ``stack`` removes."""
    if keep is None:
        made = tempfile.TemporaryDirectory(prefix="tlswarm-det-", ignore_cleanup_errors=True)
        return Path(stack.enter_context(made))
    folder = Path(keep)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise TlswarmError(
            f"--keep {folder}: cannot create the folder ({error.strerror})"
        ) from None
    return folder


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m tlswarm.coordinator.determinism",
        description="Run a scenario twice through the real processes and compare the logs "
        "(every payload except wall_* fields). Exit 0 identical, 1 different, 2 bad input.",
    )
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--seed", type=int, help="override [run] seed")
    p.add_argument("--max-ticks", type=int, help="override [run] max_ticks")
    p.add_argument("--keep", metavar="DIR", help="keep both logs in DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    try:
        report = check_determinism(
            args.scenario, seed=args.seed, max_ticks=args.max_ticks, keep=args.keep
        )
    except TlswarmError as error:
        print(f"determinism: {error}", file=sys.stderr)
        return exit_code(error)
    if args.json:
        print(json.dumps(report.to_json(), sort_keys=True))
    else:
        print(report.describe())
    return 0 if report.identical else 1


if __name__ == "__main__":
    sys.exit(main())
