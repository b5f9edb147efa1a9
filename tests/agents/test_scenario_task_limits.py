"""A task past the translation's proposition limit is refused at launch, not by its robot."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tlswarm.agents.logic.translate import MAX_PROPOSITIONS
from tlswarm.agents.scenario import parse_scenario
from tlswarm.core.scenario import ScenarioError

ROOT = Path(__file__).resolve().parents[2]


def scenario(props: int) -> str:
    task = " & ".join(f"F p{k}" for k in range(props))
    return (
        '[run]\nname = "wide"\nmax_ticks = 5\n\n[world]\nmap = """\n#####\n#...#\n#####\n"""\n\n'
        f'[[robot]]\nstart = [1, 1]\ntask = "{task}"\n'
    )


def test_the_limit_itself_is_accepted() -> None:
    assert parse_scenario(scenario(MAX_PROPOSITIONS)).robots


def test_one_more_proposition_is_located_and_refused() -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(scenario(MAX_PROPOSITIONS + 1), source="wide.toml")
    text = str(info.value)
    assert text.startswith("wide.toml:") and "task" in text
    assert f"{MAX_PROPOSITIONS + 1} propositions" in text and f"at most {MAX_PROPOSITIONS}" in text


def test_tlswarm_run_refuses_it_with_exit_2_before_any_process(tmp_path: Path) -> None:
    path = tmp_path / "wide.toml"
    path.write_text(scenario(MAX_PROPOSITIONS + 1))
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "tlswarm.coordinator",
            "run",
            str(path),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "propositions" in done.stderr
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").rglob("*.mcap"))
