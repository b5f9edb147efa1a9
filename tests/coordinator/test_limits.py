"""README "Limits": each bound refused at once with one line and exit 2, and its flag raises it."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def cli(*args: str, cwd: Path = ROOT) -> tuple[int, str, str, float]:
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "tlswarm", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=cwd,
    )
    return done.returncode, done.stdout, done.stderr, time.monotonic() - started


def refused(args: tuple[str, ...], fragment: str, cwd: Path = ROOT) -> float:
    code, _, err, seconds = cli(*args, cwd=cwd)
    assert code == 2, err
    assert len(err.rstrip("\n").split("\n")) == 1 and "Traceback" not in err, err
    assert fragment in err, err
    return seconds


def scenario(tmp_path: Path, edit: str = "", extra: str = "") -> Path:
    text = (EXAMPLES / "explore.toml").read_text(encoding="utf-8")
    if edit:
        old, new = edit.split("=>")
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "s.toml"
    path.write_text(text + extra, encoding="utf-8")
    return path


def test_robots_per_host_and_the_flag(tmp_path: Path) -> None:
    swarm = str(EXAMPLES / "swarm.toml")
    refused(("run", swarm, "--check", "--max-robots", "4"), "8 robots to start on this host")
    code, out, err, _ = cli("run", swarm, "--check", "--max-robots", "8", "--json")
    assert code == 0, err
    assert len(json.loads(out)["robots"]) == 8


def test_a_million_robots_is_refused_at_once(tmp_path: Path) -> None:
    many = '\n[[robot]]\nstart = [1, 1]\ntask = "F base"\n' * 10**6
    seconds = refused(("run", str(scenario(tmp_path, extra=many)), "--check"), "at most 4 MB")
    assert seconds < 10


def test_sensing_range_past_the_map_is_clamped(tmp_path: Path) -> None:
    from tlswarm.agents.scenario import load_scenario

    path = scenario(tmp_path, "range = 3=>range = 1000000")
    assert load_scenario(path).sensing.range == 30 + 30  # rows + cols of the 30x30 map
    code, _, err, seconds = cli("run", str(path), "--check")
    assert code == 0 and seconds < 10, err


def test_map_cells_are_checked_on_the_text(tmp_path: Path) -> None:
    big = "\n".join(["." * 1100] * 1000)
    path = tmp_path / "m.txt"
    path.write_text(big, encoding="utf-8")
    refused(("plan", "--map", str(path), "--start", "0,0", "F a"), "1100000 cells")


def test_plan_product_and_the_flag(tmp_path: Path) -> None:
    path = tmp_path / "m.txt"
    path.write_text("a" + "." * 98 + "b\n" + "\n".join(["." * 100] * 99), encoding="utf-8")
    refused(("plan", "--map", str(path), "--start", "5,5", "F a & F b", "--max-product", "100"),
            "--max-product")  # fmt: skip
    code, out, err, _ = cli("plan", "--map", str(path), "--start", "5,5", "F a & F b", "--json")
    assert code == 0, err
    assert json.loads(out)["satisfiable"]


@pytest.mark.parametrize("command", ["dfa", "monitor", "plan"])
def test_translation_limits_are_flags(command: str, tmp_path: Path) -> None:
    trace = tmp_path / "t.json"
    trace.write_text("[]", encoding="utf-8")
    grid = tmp_path / "m.txt"
    grid.write_text("abc\n...\n", encoding="utf-8")
    rest = {
        "dfa": (),
        "monitor": ("--trace", str(trace)),
        "plan": ("--map", str(grid), "--start", "1,1"),
    }
    formula = "F a & F b & F c"
    refused((command, formula, *rest[command], "--max-states", "3"), "more than 3 states")
    refused((command, formula, *rest[command], "--max-propositions", "2"), "propositions")
    refused((command, formula, *rest[command], "--max-propositions", "25"), "at most 24")
    code, _, err, _ = cli(command, formula, *rest[command], "--max-states", "8")
    assert code in (0, 1), err  # 8 states: exactly enough


def test_monitor_trace_steps(tmp_path: Path) -> None:
    trace = tmp_path / "t.json"
    trace.write_text(json.dumps([["a"]] * 50), encoding="utf-8")
    refused(("monitor", "F a", "--trace", str(trace), "--max-steps", "10"), "50 steps")
    code, _, err, _ = cli("monitor", "F a", "--trace", str(trace), "--max-steps", "50")
    assert code == 0, err


def test_log_size_flag() -> None:
    golden = str(ROOT / "tests" / "data" / "golden.mcap")
    code, _, err, _ = cli("info", golden, "--max-log-mb", "1")
    assert code == 0, err
    refused(("info", golden, "--max-log-mb", "0"), "expected a positive integer")


def test_sweep_points(tmp_path: Path) -> None:
    text = (EXAMPLES / "sweeps" / "small.toml").read_text(encoding="utf-8")
    path = tmp_path / "sw.toml"
    path.write_text(text.replace("seeds = [1, 2]", "seeds = 100000"), encoding="utf-8")
    assert refused(("sweep", str(path), "--dry-run"), "at most 2000") < 10


def test_csl_deep_and_unusable_bounds() -> None:
    model = str(EXAMPLES / "ctmdp" / "grid_5x5.json")
    refused(("csl", model, "Pmax=? [F " + "!" * 1000 + "goal]"), "nested more than 100")
    refused(("csl", model, "Pmax=? [F " + "avoid & " * 1000 + "goal]"), "nested more than 100")
    # A formula error quotes its window and caret (3 lines), not the whole formula.
    code, _, err, _ = cli("csl", model, "Pmax=? [!avoid U<=1e-320 goal]")
    assert code == 2 and "not a usable time" in err and len(err.splitlines()) == 3, err
