"""Every command as a real subprocess on generated bad input: exit 0, 1 or 2 (one line), only.

The default budget is a few seeded inputs per command (reproducible in CI);
``TLSWARM_FUZZ_EXAMPLES=N`` runs N per command, and ``python -m tests.fuzz.explore`` runs a
large budget and saves what breaks to tests/fuzz/corpus/.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import pytest

from tests.fuzz.generators import GENERATORS, cases
from tests.fuzz.runner import run_case

DEFAULT_EXAMPLES = 10
SEED = 20261218


def _examples() -> int:
    return int(os.environ.get("TLSWARM_FUZZ_EXAMPLES", DEFAULT_EXAMPLES))


@pytest.mark.timeout(600)
@pytest.mark.parametrize("command", list(GENERATORS))
def test_command_answers_bad_input_in_one_line(command: str, fuzz_context) -> None:
    batch = list(cases(command, SEED, _examples(), fuzz_context))
    with ThreadPoolExecutor(2) as pool:
        outcomes = list(pool.map(run_case, batch))
    broken = [
        f"{case.label} {' '.join(a[:80] for a in case.args)[:200]!r}: {problem}"
        for case, outcome in zip(batch, outcomes, strict=True)
        if (problem := outcome.problem()) is not None
    ]
    assert not broken, "\n".join(broken)


def test_the_judge_rejects_what_it_must() -> None:
    """The oracle itself: a traceback, exit 3, two lines at exit 2 and a hang all fail."""
    from tests.fuzz.runner import Outcome

    assert Outcome(0, b"", b"", 0.1).problem() is None
    assert Outcome(1, b"", b"", 0.1).problem() is None
    assert Outcome(2, b"", b"tlswarm x: bad\n", 0.1).problem() is None
    assert Outcome(2, b"", b"tlswarm x: column 2: bad\n  F (\n    ^\n", 0.1).problem() is None
    assert Outcome(2, b"", b"one\ntwo\n", 0.1).problem() is not None
    assert Outcome(1, b"", b"Traceback (most recent call last):\n", 0.1).problem() is not None
    assert Outcome(3, b"", b"internal error\n", 0.1).problem() is not None
    assert Outcome(-9, b"", b"", 0.1).problem() is not None
    assert Outcome(None, b"", b"", 10.0).problem() is not None
    assert Outcome(2, b"", b"", 0.1).problem() is not None
