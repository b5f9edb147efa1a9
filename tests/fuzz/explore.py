"""Run the fuzz generators at a large budget and keep every breaking input in the corpus.

    .venv/bin/python -m tests.fuzz.explore --examples 150 --jobs 2 [--seed 1] [--only dfa,csl]

Prints per command the inputs run and the failures; each failure is saved to
tests/fuzz/corpus/ (then review it, and fix the bug or mark it ``xfail`` with the reason).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from tests.fuzz.generators import GENERATORS, cases
from tests.fuzz.runner import run_case, save_to_corpus
from tests.fuzz.session_log import golden, make_log


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--examples", type=int, default=150, help="inputs per command")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--only", default="", help="comma-separated commands")
    p.add_argument("--no-save", action="store_true")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        ctx = {"log": make_log(Path(folder)), "golden": golden()}
    commands = [c for c in GENERATORS if not args.only or c in args.only.split(",")]
    totals = {}
    for command in commands:
        started = time.monotonic()
        batch = list(cases(command, args.seed, args.examples, ctx))
        with ThreadPoolExecutor(args.jobs) as pool:
            outcomes = list(pool.map(run_case, batch))
        failures = 0
        slowest = max(o.seconds for o in outcomes)
        for case, outcome in zip(batch, outcomes, strict=True):
            problem = outcome.problem()
            if problem is None:
                continue
            failures += 1
            where = "" if args.no_save else f" -> {save_to_corpus(case, problem)}"
            print(
                f"  {case.label} {' '.join(a[:60] for a in case.args)[:160]!r}: "
                f"{problem[:300]}{where}",
                flush=True,
            )
        codes: dict[str, int] = {}
        for o in outcomes:
            codes[str(o.code)] = codes.get(str(o.code), 0) + 1
        totals[command] = {
            "inputs": len(batch),
            "failures": failures,
            "exits": codes,
            "slowest_s": round(slowest, 2),
            "wall_s": round(time.monotonic() - started, 1),
        }
        print(f"{command}: {json.dumps(totals[command], sort_keys=True)}", flush=True)
    print(json.dumps(totals, sort_keys=True))
    return 1 if any(t["failures"] for t in totals.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
