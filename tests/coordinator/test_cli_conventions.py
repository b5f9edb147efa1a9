"""The command line's conventions (issue 19): light start-up, exit codes, one-line errors."""

from __future__ import annotations

import json
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import tlswarm
import tlswarm.coordinator.commands as commands
from tlswarm.coordinator.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
HEAVY = ("numpy", "scipy", "zenoh", "mcap", "pymunk", "rerun", "networkx")


def tlswarm_cli(
    *args: str, stdin: str | None = None, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tlswarm", *args],
        capture_output=True,
        text=True,
        timeout=120,
        input=stdin,
        env=None if env is None else {**os.environ, **env},
        cwd=ROOT,
    )


def one_line(text: str) -> str:
    lines = text.rstrip("\n").split("\n")
    assert len(lines) == 1, text
    assert "Traceback" not in text
    return lines[0]


def test_table_lists_every_command_module() -> None:
    modules = {m.name for m in pkgutil.iter_modules(commands.__path__) if m.name[0] != "_"}
    assert set(COMMANDS) == modules


def test_registering_imports_no_implementation() -> None:
    # `tlswarm --help` and `tlswarm CMD --help` import none of numpy, scipy, zenoh, mcap...
    code = (
        "import sys\n"
        "from tlswarm.coordinator.cli import COMMANDS, build_parser\n"
        "build_parser(None)\n"
        "for name in COMMANDS: build_parser(name)\n"
        f"print([m for m in {HEAVY!r} if m in sys.modules])\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_help(name: str) -> None:
    done = tlswarm_cli(name, "--help")
    assert done.returncode == 0, done.stderr
    assert f"usage: tlswarm {name}" in done.stdout


def test_version() -> None:
    done = tlswarm_cli("--version")
    assert done.returncode == 0
    assert done.stdout.strip() == f"tlswarm {tlswarm.__version__}"


def test_argparse_errors_are_one_line_exit_2() -> None:
    for args in (("dfa",), ("run", "x.toml", "--max-ticks", "x"), ("nosuch",), ()):
        done = tlswarm_cli(*args)
        assert done.returncode == 2, (args, done.stderr)
        assert one_line(done.stderr).startswith("tlswarm"), args


def test_unexpected_exception_is_exit_3_with_a_details_file(tmp_path: Path) -> None:
    # A bug of ours (here a handler that divides by zero) must not look like a verdict (1).
    code = (
        "import sys\n"
        "import tlswarm.coordinator.commands.dfa as dfa\n"
        "dfa.run = lambda args: 1 / 0\n"
        "from tlswarm.coordinator.cli import main\n"
        "sys.exit(main(['dfa', 'F a']))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "TMPDIR": str(tmp_path)},
    )
    assert done.returncode == 3, done.stderr
    line = one_line(done.stderr)
    prefix = "tlswarm dfa: internal error: ZeroDivisionError: division by zero, please report; "
    assert line.startswith(prefix + "details in "), line
    details = Path(line.split("details in ", 1)[1])
    assert details.parent == tmp_path
    assert "Traceback" in details.read_text() and "ZeroDivisionError" in details.read_text()


def test_formula_from_file_and_stdin(tmp_path: Path) -> None:
    text = tlswarm_cli("dfa", "F (a & F b)", "--json")
    assert text.returncode == 0, text.stderr
    path = tmp_path / "task.ltl"
    path.write_text("# the task\nF (a &\n  F b)\n")
    from_file = tlswarm_cli("dfa", f"@{path}", "--json")
    from_stdin = tlswarm_cli("dfa", "@-", "--json", stdin="F (a & F b)\n")
    assert from_file.stdout == text.stdout and from_stdin.stdout == text.stdout
    for bad in ("@", f"@{tmp_path / 'missing.ltl'}"):
        done = tlswarm_cli("dfa", bad)
        assert done.returncode == 2 and one_line(done.stderr).startswith("tlswarm dfa: FORMULA @")
    both = tlswarm_cli("monitor", "@-", "--trace", "-", stdin="[]")
    assert both.returncode == 2 and "both from stdin" in one_line(both.stderr)


def test_monitor_exit_codes(tmp_path: Path) -> None:
    bad = tlswarm_cli("monitor", "x U y", "--trace", "-", "--json", stdin='[["x"], []]')
    assert bad.returncode == 1, bad.stderr
    assert json.loads(bad.stdout)["verdict"] == "bad"
    good = tlswarm_cli("monitor", "F x", "--trace", "-", stdin='[["x"]]')
    assert good.returncode == 0 and good.stdout.rstrip().endswith("verdict: good")
    open_ = tlswarm_cli("monitor", "F x", "--trace", "-", stdin="[[]]")
    assert open_.returncode == 0 and "verdict: inconclusive" in open_.stdout


def test_csl_threshold_exit_codes() -> None:
    model = str(EXAMPLES / "ctmdp" / "example_3_2.json")
    value = tlswarm_cli("csl", model, "Pmax=? [F<=1 b]", "--json")
    assert value.returncode == 0, value.stderr
    p = json.loads(value.stdout)["value"]
    assert 0 < p < 1
    # The threshold just below and just above the computed value: satisfied 0, not 1.
    held = tlswarm_cli("csl", model, f"P>={p / 2} [F<=1 b]", "--json")
    assert held.returncode == 0 and json.loads(held.stdout)["holds"] is True
    failed = tlswarm_cli("csl", model, f"P>={min(1.0, p * 1.5)} [F<=1 b]")
    assert failed.returncode == 1, failed.stderr
    assert "not satisfied" in failed.stdout
    neither = tlswarm_cli("csl", model)
    assert neither.returncode == 2 and "FORMULA or --specs" in one_line(neither.stderr)


def test_csl_specs_file(tmp_path: Path) -> None:
    model = str(EXAMPLES / "ctmdp" / "example_3_2.json")
    specs = tmp_path / "specs.csl"
    specs.write_text("# two queries\nPmax=? [F<=1 b]\n\nSmax=? [a]\n")
    done = tlswarm_cli("csl", model, "--specs", str(specs), "--json")
    assert done.returncode == 0, done.stderr
    results = json.loads(done.stdout)["results"]
    assert [r["line"] for r in results] == [2, 4]
    for r, text in zip(results, ("Pmax=? [F<=1 b]", "Smax=? [a]"), strict=True):
        alone = json.loads(tlswarm_cli("csl", model, text, "--json").stdout)
        assert r["value"] == alone["value"]
    specs.write_text("Pmax=? [F<=1 b]\nPmax=? [F<=1 nosuch]\n")
    bad = tlswarm_cli("csl", model, "--specs", str(specs))
    assert bad.returncode == 2
    assert bad.stderr.startswith(f"tlswarm csl: {specs}:2: ")


def test_csl_shipped_specs_file() -> None:
    # The DICE specifications 3.1-3.4 (examples/dice/specs.csl) on the reduced model.
    done = tlswarm_cli(
        "csl",
        str(EXAMPLES / "dice" / "dice.json"),
        "--specs",
        str(EXAMPLES / "dice" / "specs.csl"),
        "--epsilon",
        "1e-4",
        "--json",
    )
    assert done.returncode == 0, done.stderr
    values = [r["value"] for r in json.loads(done.stdout)["results"]]
    # benchmarks/results/bench_dice.md's computed column (432 states, epsilon 1e-4)
    assert values == pytest.approx([0.4193, 0.9896, 0.5560, 0.4142], abs=1e-4)


def test_plan_from_scenario() -> None:
    scenario = str(EXAMPLES / "explore.toml")
    done = tlswarm_cli("plan", "--scenario", scenario, "--json")
    assert done.returncode == 0, done.stderr
    plan = json.loads(done.stdout)
    assert plan["satisfiable"] and plan["cost"] == len(plan["path"]) - 1
    bad = tlswarm_cli("plan", "--scenario", scenario, "--robot", "5")
    assert bad.returncode == 2 and "--robot 5" in one_line(bad.stderr)
    both = tlswarm_cli("plan", "F a", "--scenario", scenario, "--map", scenario)
    assert both.returncode == 2


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--out", "FILE"], "--out: FILE is a file"),
        (["--out", "FILE/sub"], "--out: FILE/sub is under FILE, which is a file"),
        (["--log", "DIR"], "--log: DIR is a directory"),
        (["--max-ticks", "-1"], "--max-ticks: -1 is out of range"),
        (["--max-ticks", "0"], "--max-ticks: 0 is out of range"),
        (["--seed", "-1"], "--seed: -1 is out of range"),
        (["--seed", str(2**63)], f"--seed: {2**63} is out of range"),
        (["--port", "70000"], "--port: 70000 is out of range"),
    ],
)
def test_run_bad_options_exit_2_before_any_process(
    tmp_path: Path, args: list[str], expected: str
) -> None:
    file = tmp_path / "afile"
    file.write_text("")
    args = [a.replace("FILE", str(file)).replace("DIR", str(tmp_path)) for a in args]
    expected = expected.replace("FILE", str(file)).replace("DIR", str(tmp_path))
    done = tlswarm_cli("run", str(EXAMPLES / "explore.toml"), *args)
    assert done.returncode == 2, done.stderr
    assert one_line(done.stderr).startswith(f"tlswarm run: {expected}")


def test_run_without_robots_is_refused(tmp_path: Path) -> None:
    text = (EXAMPLES / "explore.toml").read_text()
    scenario = tmp_path / "empty.toml"
    scenario.write_text(text[: text.index("[[robot]]")])
    for extra in ([], ["--check"]):
        done = tlswarm_cli("run", str(scenario), "--out", str(tmp_path / "runs"), *extra)
        assert done.returncode == 2, done.stderr
        assert str(scenario) in one_line(done.stderr) and "robot" in done.stderr
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("name", ["explore.toml", "swarm.toml", "team4.toml", "noisy.toml"])
def test_run_check_starts_nothing(tmp_path: Path, name: str) -> None:
    out = tmp_path / "runs"
    done = tlswarm_cli("run", str(EXAMPLES / name), "--out", str(out), "--check", "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["robots"] and all(r["mind"] for r in report["robots"])
    assert not out.exists()  # nothing created, nothing started


def test_run_check_applies_the_overrides() -> None:
    scenario = EXAMPLES / "explore.toml"
    done = tlswarm_cli("run", str(scenario), "--check", "--seed", "3", "--max-ticks", "9")
    assert done.returncode == 0, done.stderr
    assert "seed 3, max_ticks 9" in done.stdout


def test_every_json_output_is_one_sorted_object_on_one_line(tmp_path: Path) -> None:
    golden = str(ROOT / "tests" / "data" / "golden.mcap")
    map_file = tmp_path / "map.txt"
    map_file.write_text("#####\n#a.b#\n#####\n")
    sweep = sorted((EXAMPLES / "sweeps").glob("*.toml"))[0]
    calls = [
        ("dfa", "F a"),
        ("monitor", "F a", "--trace", "-"),
        ("plan", "F (a & F b)", "--map", str(map_file), "--start", "1,2"),
        ("project", "F a & F b", "--alphabet", "r1=a", "--alphabet", "r2=b"),
        ("csl", str(EXAMPLES / "ctmdp" / "example_3_2.json"), "Pmax=? [F<=1 b]"),
        ("synth", "F g", "--outputs", "g"),
        ("run", str(EXAMPLES / "explore.toml"), "--check"),
        ("info", golden),
        ("check", golden, "F a"),
        ("replay", golden, "--robot", "0"),
        ("sweep", str(sweep), "--dry-run"),
        ("world", "--size", "8x9", "--seed", "1"),
    ]
    for call in calls:
        done = tlswarm_cli(*call, "--json", stdin="[]")
        assert done.returncode in (0, 1), (call, done.stderr)
        line = one_line(done.stdout)
        value = json.loads(line)
        assert isinstance(value, dict), call
        assert line == json.dumps(value, sort_keys=True), call
