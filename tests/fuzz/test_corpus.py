"""Every input that ever broke a command, replayed: it must now get an allowed outcome."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.fuzz.runner import CORPUS, Case, run_case

ENTRIES = sorted(CORPUS.glob("*.json"))


def _param(path: Path):  # type: ignore[no-untyped-def]
    data = json.loads(path.read_text(encoding="utf-8"))
    marks = []
    if data.get("xfail"):
        # A bug in a file this suite's owners may not edit: kept, expected to fail, reported.
        marks.append(pytest.mark.xfail(reason=data["xfail"], strict=True))
    return pytest.param(data, id=path.stem, marks=marks)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("entry", [_param(p) for p in ENTRIES])
def test_corpus_entry(entry: dict) -> None:
    case = Case.from_json(entry)
    problem = run_case(case).problem()
    assert problem is None, f"{entry.get('found', '')}\nnow: {problem}"
