"""Under ``python -O`` (asserts off) the translation gives the same automata (an assert once
held a side effect: true and false were interned inside it)."""

from __future__ import annotations

import subprocess
import sys

_PROBE = """
from tlswarm.agents.logic.translate import to_dfa
for text in ["F (a & F b)", "!c U (a | b)", "F a & F b & (!a U b)"]:
    d = to_dfa(text)
    print(text, d.num_states, sorted(d.accepting), sorted(d.rejecting), d.delta.tolist())
"""


def test_translation_is_the_same_with_asserts_off() -> None:
    runs = [
        subprocess.run(
            [sys.executable, *flags, "-c", _PROBE], capture_output=True, text=True, check=False
        )
        for flags in ([], ["-O"])
    ]
    assert all(r.returncode == 0 for r in runs), [r.stderr for r in runs]
    assert runs[0].stdout == runs[1].stdout and runs[0].stdout.count("\n") == 3
