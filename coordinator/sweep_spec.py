"""SWEEP.toml: parse and validate a sweep, expand its grid, build each point's scenario text."""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from tlswarm.agents.scenario import parse_scenario
from tlswarm.coordinator.worldgen import World as GeneratedWorld
from tlswarm.coordinator.worldgen import WorldError, generate, parse_size
from tlswarm.core.errors import TlswarmError
from tlswarm.core.scenario import Scenario, ScenarioError

TASK_FAMILIES = ("base", "sequence", "conjunction")
DEFAULT_TIMEOUT_S = 1800.0


class SweepError(TlswarmError):
    """A sweep file is wrong: the message names the file, line, key and what was expected."""


def _positive_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 1


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and not math.isnan(v)


def _probability(v: Any) -> bool:
    return _number(v) and 0.0 <= v <= 1.0


def _size(v: Any) -> bool:
    if not isinstance(v, str):
        return False
    try:
        parse_size(v)
    except WorldError:
        return False
    return True


def _int_to(hi: int) -> Any:
    """A check: a positive integer at most ``hi`` (a bound of README "Limits")."""
    return lambda v: _positive_int(v) and v <= hi


# Parameter -> (check, what is expected), in the order columns and plots list them.
PARAMETERS: dict[str, tuple[Any, str]] = {
    "robots": (_int_to(128), "a positive integer (robot count, at most 128 per host)"),
    "world": (_size, "a generated world size 'ROWSxCOLS' (each 5..1000)"),
    "rooms": (_int_to(100_000), "a positive integer (rooms of the generated world)"),
    "requests_per_type": (_int_to(100_000), "a positive integer (cells per request type)"),
    "comm_range": (lambda v: _number(v) and v >= 0, "a non-negative number (cells; inf allowed)"),
    "sensing_range": (_positive_int, "a positive integer (cells)"),
    "false_positive": (_probability, "a probability in [0, 1]"),
    "false_negative": (_probability, "a probability in [0, 1]"),
    "slip": (_probability, "a probability in [0, 1]"),
    "known": (lambda v: v in ("all", "start"), "'all' or 'start'"),
    "task_family": (lambda v: v in TASK_FAMILIES, f"one of {list(TASK_FAMILIES)}"),
    "task_size": (_int_to(16), "1..16 (requests in the task: propositions per task)"),
    "max_ticks": (_int_to(10**9), "a positive integer (at most 10^9)"),
}
_SWEEP_KEYS = {
    "name": "a name (letters, digits, '_', '-', '.')",
    "base": "a path to the base scenario TOML, relative to the sweep file",
    "scenario": "an inline base scenario (TOML text)",
    "seeds": "a list of non-negative integers, or a count n (seeds 0..n-1)",
    "timeout_s": "a positive number of seconds per point",
    "jobs": "a positive integer (concurrent runs)",
}


@dataclass(frozen=True, kw_only=True)
class Point:
    """One run of the sweep: its parameters (swept and fixed), seed and scenario text."""

    index: int
    key: str
    params: dict[str, Any]
    seed: int
    scenario: str

    @property
    def scenario_sha(self) -> str:
        return hashlib.sha256(self.scenario.encode()).hexdigest()[:16]

    def label(self, swept: tuple[str, ...]) -> str:
        return _label(self.params, swept)


def _label(params: dict[str, Any], swept: tuple[str, ...]) -> str:
    """The swept parameters' values (all of them when nothing is swept)."""
    return " ".join(f"{k}={params[k]}" for k in (swept or params)) or "base"


@dataclass(frozen=True, kw_only=True)
class SweepSpec:
    name: str
    source: str
    base: Scenario
    grid: dict[str, tuple[Any, ...]]  # every parameter given, in PARAMETERS order
    swept: tuple[str, ...]  # those with more than one value: the plots' x axes
    seeds: tuple[int, ...]
    timeout_s: float
    jobs: int | None
    points: tuple[Point, ...]


def point_key(params: dict[str, Any], seed: int) -> str:
    """The identity of a point for resuming: its parameters and seed, nothing else."""
    text = json.dumps({"params": params, "seed": seed}, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


#: Points (grid combinations x seeds) a sweep may have (README "Limits"): each is a real run
#: of seconds to minutes, and every point's scenario is built and checked before any starts.
MAX_POINTS = 2_000
#: A sweep file is a few lines and a base scenario (tomllib reads ~1 MB a second here).
MAX_SWEEP_BYTES = 4 << 20


def load_sweep(path: str | Path) -> SweepSpec:
    path = Path(path)
    try:
        if path.stat().st_size > MAX_SWEEP_BYTES:
            raise SweepError(
                f"{path}: the file has {path.stat().st_size} bytes; expected a sweep of at most "
                f"{MAX_SWEEP_BYTES >> 20} MB"
            )
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError(f"{path}: no such sweep file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise SweepError(f"{path}: cannot read the sweep ({error})") from None
    return parse_sweep(text, source=str(path), directory=path.parent)


def parse_sweep(text: str, *, source: str = "<sweep>", directory: Path | None = None) -> SweepSpec:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise SweepError(f"{source}: not valid TOML: {error}") from None
    except RecursionError:
        raise SweepError(
            f"{source}: not valid TOML: arrays or inline tables nested too deeply"
        ) from None
    fail = _Fail(source, text)
    sweep, grid_table = _tables(data, fail)
    name = sweep.get("name", Path(source).stem if source != "<sweep>" else "sweep")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        fail("sweep", "name", f"expected {_SWEEP_KEYS['name']}, got {name!r}")
    base_text, base_source = _base_text(sweep, directory, fail)
    try:
        base = parse_scenario(base_text, source=base_source)
    except ScenarioError as error:
        where = fail.line("sweep", "base" if "base" in sweep else "scenario")
        raise SweepError(f"{source}:{where}: [sweep] base scenario: {error}") from None
    seeds = _seeds(sweep.get("seeds", [base.seed]), fail)
    timeout_s = sweep.get("timeout_s", DEFAULT_TIMEOUT_S)
    if not _number(timeout_s) or timeout_s <= 0:
        fail("sweep", "timeout_s", f"expected {_SWEEP_KEYS['timeout_s']}, got {timeout_s!r}")
    jobs = sweep.get("jobs")
    if jobs is not None and not _positive_int(jobs):
        fail("sweep", "jobs", f"expected {_SWEEP_KEYS['jobs']}, got {jobs!r}")
    grid = _grid(grid_table, base, fail)
    count = len(seeds) * math.prod(len(v) for v in grid.values())
    if count > MAX_POINTS:
        fail(
            "grid",
            None,
            f"{count} points (grid combinations x {len(seeds)} seeds), more than {MAX_POINTS}; "
            "expected a smaller grid or fewer seeds (split the sweep)",
        )
    swept = tuple(k for k, v in grid.items() if len(v) > 1)
    return SweepSpec(
        name=name,
        source=source,
        base=base,
        grid=grid,
        swept=swept,
        seeds=seeds,
        timeout_s=float(timeout_s),
        jobs=jobs,
        points=_points(base, grid, swept, seeds, source),
    )


class _Fail:
    """Raises the SweepError of a table (and key) of one sweep file, with its line number."""

    def __init__(self, source: str, text: str) -> None:
        self.source = source
        self.lines = text.splitlines()

    def line(self, table: str, key: str | None) -> int:
        return _line_of(self.lines, table, key)

    def __call__(self, table: str, key: str | None, message: str) -> NoReturn:
        raise SweepError(
            f"{self.source}:{self.line(table, key)}: [{table}]"
            + (f" {key}" if key else "")
            + f": {message}"
        )


def _tables(data: dict[str, Any], fail: _Fail) -> tuple[dict[str, Any], dict[str, Any]]:
    """The [sweep] and [grid] tables, with no unknown table or [sweep] key."""
    for table in data:
        if table not in ("sweep", "grid"):
            fail(table, None, "unknown table; expected [sweep] and [grid]")
    sweep = data.get("sweep")
    if not isinstance(sweep, dict):
        fail("sweep", None, "missing: expected a [sweep] table with base (or scenario) and seeds")
    grid_table = data.get("grid", {})
    if not isinstance(grid_table, dict):
        fail("grid", None, "expected a table of parameters")
    for key in sweep:
        if key not in _SWEEP_KEYS:
            fail("sweep", key, f"unknown key; expected one of {sorted(_SWEEP_KEYS)}")
    return sweep, grid_table


def _grid(table: dict[str, Any], base: Scenario, fail: _Fail) -> dict[str, tuple[Any, ...]]:
    """Every [grid] parameter's values (checked), in PARAMETERS order, and their combinations
    checked: the parameters some need, and none tied to the base map's own world."""
    grid: dict[str, tuple[Any, ...]] = {}
    for key, value in table.items():
        if key not in PARAMETERS:
            fail("grid", key, f"unknown parameter; expected one of {list(PARAMETERS)}")
        check, expected = PARAMETERS[key]
        values = value if isinstance(value, list) else [value]
        if not values:
            fail("grid", key, f"an empty list; expected {expected} or a list of them")
        for v in values:
            if not check(v):
                fail("grid", key, f"expected {expected} (or a list of them), got {v!r}")
        if len(set(map(repr, values))) != len(values):
            fail("grid", key, f"a value is listed twice in {values}")
        grid[key] = tuple(values)
    grid = {k: grid[k] for k in PARAMETERS if k in grid}
    for key, needs in (
        ("rooms", "world"),
        ("requests_per_type", "world"),
        ("task_size", "task_family"),
    ):
        if key in grid and needs not in grid:
            fail("grid", key, f"only meaningful with {needs!r} in [grid]")
    if "task_family" in grid and "task_size" not in grid and set(grid["task_family"]) != {"base"}:
        fail("grid", "task_family", "a task family needs 'task_size' in [grid]")
    if "world" in grid and base.uncertain:
        fail("grid", "world", "the base scenario has [uncertain] regions, tied to its own map")
    return grid


def _points(
    base: Scenario,
    grid: dict[str, tuple[Any, ...]],
    swept: tuple[str, ...],
    seeds: tuple[int, ...],
    source: str,
) -> tuple[Point, ...]:
    """Every point of the grid x seeds, its scenario built and parsed (a point the scenario
    parser refuses is a SweepError naming the point)."""
    families = set(grid.get("task_family", ())) - {"base"}
    family_types = max(grid.get("task_size", (0,))) if families else 0
    points = []
    for index, (params, seed) in enumerate(_expand(base, grid, seeds)):
        label = _label(params, swept)
        try:
            scenario = build_point(
                base,
                params,
                seed,
                family_types=family_types,
                base_types="base" in grid.get("task_family", ("base",)),
            )
            parse_scenario(scenario, source=f"point {label} seed={seed}")
        except (ScenarioError, WorldError) as error:
            raise SweepError(f"{source}: point {label} seed={seed}: {error}") from None
        points.append(
            Point(
                index=index,
                key=point_key(params, seed),
                params=params,
                seed=seed,
                scenario=scenario,
            )
        )
    return tuple(points)


def _base_text(sweep: dict[str, Any], directory: Path | None, fail: _Fail) -> tuple[str, str]:
    if ("base" in sweep) == ("scenario" in sweep):
        fail("sweep", None, "expected exactly one of 'base' (a scenario file) or 'scenario'")
    if "scenario" in sweep:
        if not isinstance(sweep["scenario"], str):
            fail("sweep", "scenario", "expected the base scenario as a TOML string")
        return sweep["scenario"], "<scenario>"  # the parser names such a run "run"
    if not isinstance(sweep["base"], str):
        fail("sweep", "base", f"expected {_SWEEP_KEYS['base']}")
    path = (directory or Path.cwd()) / sweep["base"]
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except (OSError, UnicodeDecodeError) as error:
        fail("sweep", "base", f"cannot read {path} ({getattr(error, 'strerror', error)})")


def _seeds(value: Any, fail: _Fail) -> tuple[int, ...]:
    if _positive_int(value):
        if value > MAX_POINTS:  # checked before the range is made: seeds = 10**12 is a count
            fail("sweep", "seeds", f"{value} seeds; expected at most {MAX_POINTS} points")
        return tuple(range(value))
    if isinstance(value, list) and len(value) > MAX_POINTS:
        fail("sweep", "seeds", f"{len(value)} seeds; expected at most {MAX_POINTS} points")
    ok = isinstance(value, list) and bool(value)
    ok = ok and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
    if not ok or len(set(value)) != len(value):
        shown = repr(value) if len(repr(value)) <= 80 else repr(value)[:80] + "..."
        fail("sweep", "seeds", f"expected {_SWEEP_KEYS['seeds']} (no repeats), got {shown}")
    return tuple(value)


def _expand(
    base: Scenario, grid: dict[str, tuple[Any, ...]], seeds: tuple[int, ...]
) -> Iterator[tuple[dict[str, Any], int]]:
    """The grid's product in parameter order, seeds innermost."""
    names = list(grid)
    for combo in itertools.product(*(grid[n] for n in names)):
        params = dict(zip(names, combo, strict=True))
        for seed in seeds:
            yield params, seed


def _line_of(lines: list[str], table: str, key: str | None) -> int:
    current, table_line = None, 1
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        header = re.match(r"^\[\s*([A-Za-z0-9_.-]+)\s*\]", line)
        if header:
            current = header.group(1)
            if current == table:
                table_line = number
            continue
        if current == table and key is not None and re.match(rf"^{re.escape(key)}\s*=", line):
            return number
    return table_line


# ---- building a point's scenario -------------------------------------------------------------


def task_types(base: Scenario, params: dict[str, Any], count: int) -> tuple[str, ...]:
    """Request types a task family draws from: the base map's, or req1..reqK in a new world."""
    if "world" in params:
        return tuple(f"req{i + 1}" for i in range(count))
    return base.propositions()


def family_formula(family: str, types: tuple[str, ...]) -> str:
    """``sequence``: F (t1 & F (t2 & ... F tk)); ``conjunction``: F t1 & ... & F tk."""
    if family == "sequence":
        formula = f"F {types[-1]}"
        for t in reversed(types[:-1]):
            formula = f"F ({t} & {formula})"
        return formula
    return " & ".join(f"F {t}" for t in types)


def build_point(
    base: Scenario,
    params: dict[str, Any],
    seed: int,
    *,
    family_types: int = 0,
    base_types: bool = True,
) -> str:
    """The base scenario's TOML with this point's parameters applied (generically, as data).

    ``family_types``: how many req1..reqK request types a generated world holds for task
    families (the largest task_size of the sweep, so every task size shares the world);
    ``base_types``: whether it also holds the base map's request types (for the base tasks).
    """
    data = copy.deepcopy(tomllib.loads(base.text))
    run = data.setdefault("run", {})
    run["seed"] = seed
    if "max_ticks" in params:
        run["max_ticks"] = params["max_ticks"]
    # Drawn from the seed (and nothing else), so points that differ in other parameters share
    # a world and robot starts per seed: paired comparisons. The world draws first, then the
    # robots' starts.
    rng = np.random.default_rng([seed, 7919])
    world = None
    if "world" in params:
        world = _generated_world(data, base, params, family_types, base_types, rng)
    if "known" in params:
        data.setdefault("world", {})["known"] = params["known"]
    _apply_noise(data, params)
    robots = _robots(base, data.get("robot", []), params, world, rng)
    family = params.get("task_family", "base")
    if family != "base":
        _apply_family(data, robots, base, params, family, world)
    if "comm_range" in params:
        for robot in robots:
            robot["comm_range"] = float(params["comm_range"])
    data["robot"] = robots
    return dump_toml(data)


def _generated_world(
    data: dict[str, Any],
    base: Scenario,
    params: dict[str, Any],
    family_types: int,
    base_types: bool,
    rng: np.random.Generator,
) -> GeneratedWorld:
    """A generated world of ``params["world"]``'s size, written into ``data``'s map and labels."""
    rows, cols = parse_size(params["world"])
    wanted = set(task_types(base, params, family_types))
    if base_types:
        wanted |= set(base.propositions())
    per = params.get("requests_per_type", 1)
    requests = [(name, per) for name in sorted(wanted)]
    world = generate(rows=rows, cols=cols, rooms=params.get("rooms"), requests=requests, rng=rng)
    section = data.setdefault("world", {})
    section["map"] = world.text
    if section.get("known", "start") != "all":
        section["known"] = "start"  # a prior map of the base world means nothing here
    data["labels"] = dict(world.labels)
    return world


def _apply_noise(data: dict[str, Any], params: dict[str, Any]) -> None:
    """The sensing range, false positive/negative rates and motion slip of ``params``."""
    sensing = data.setdefault("sensing", {})
    for param, key in (
        ("sensing_range", "range"),
        ("false_positive", "false_positive"),
        ("false_negative", "false_negative"),
    ):
        if param in params:
            sensing[key] = params[param]
    if "slip" in params:
        data.setdefault("motion", {})["slip"] = params["slip"]


def _apply_family(
    data: dict[str, Any],
    robots: list[dict[str, Any]],
    base: Scenario,
    params: dict[str, Any],
    family: str,
    world: GeneratedWorld | None,
) -> None:
    """The task family's formula: the team's (with round-robin alphabets), or each robot's."""
    size = params.get("task_size", 1)
    types = task_types(base, params, size)[:size]
    if len(types) < size:
        raise ScenarioError(
            f"task_size {size}: the base map has only {len(types)} request types "
            f"{list(types)}; expected at least {size} (or generate a world)"
        )
    team = "task" in data and "formula" in data["task"] and any("task" not in r for r in robots)
    if team:
        data["task"]["formula"] = family_formula(family, types)
        for i, robot in enumerate(robots):
            # Round-robin alphabets: type j is robot (j mod n)'s; extra robots double up.
            # Every request type in the world needs a server, not only the formula's.
            present = sorted(set(world.requests) if world else set(base.propositions()))
            alphabet = list(types) + [t for t in present if t not in types]
            mine = [t for j, t in enumerate(alphabet) if j % len(robots) == i % len(robots)]
            robot["services"] = mine or [alphabet[i % len(alphabet)]]
            robot.pop("task", None)
    else:
        for i, robot in enumerate(robots):
            robot.pop("services", None)  # the base's alphabets name the base's types
            # Each robot starts the chain at a different request, so they spread out.
            turn = i % len(types)
            robot["task"] = family_formula(family, types[turn:] + types[:turn])


def _robots(
    base: Scenario,
    tables: list[dict[str, Any]],
    params: dict[str, Any],
    world: GeneratedWorld | None,
    rng: np.random.Generator,
) -> list[dict[str, Any]]:
    """``robots`` copies of the base robots (cycled); starts drawn where the base has none."""
    n = params.get("robots", len(tables))
    robots = [copy.deepcopy(tables[i % len(tables)]) for i in range(n)]
    starts: Sequence[tuple[Any, ...]]
    if world is not None:
        starts = world.start_cells(n, rng)
    else:
        keep = [tuple(t["start"]) for t in tables[:n]]
        grid = base.grid
        free = [
            (r, c)
            for r in range(grid.rows)
            for c in range(grid.cols)
            if grid.free[r, c] and not grid.labels[r, c] and (r, c) not in keep
        ]
        extra = n - len(keep)
        if extra > len(free):
            raise ScenarioError(
                f"robots {n}: the base map has room for only {len(keep) + len(free)} robots"
            )
        order = rng.permutation(len(free))[:extra]
        starts = keep + [free[int(i)] for i in order]
    for robot, start in zip(robots, starts, strict=True):
        robot["start"] = [int(start[0]), int(start[1])]
    return robots


# ---- a small TOML writer (the subset scenarios use) ------------------------------------------


def dump_toml(data: dict[str, Any]) -> str:
    """TOML for nested tables, arrays of tables and scalar/list values; round-trips tomllib."""
    out: list[str] = []
    scalars = {k: v for k, v in data.items() if not _is_table(v) and not _is_table_array(v)}
    for key, value in scalars.items():
        out.append(f"{_key(key)} = {_value(value)}")
    for key, value in data.items():
        if _is_table(value):
            _table(out, [key], value)
        elif _is_table_array(value):
            for item in value:
                out.append("")
                out.append(f"[[{_key(key)}]]")
                _body(out, [key], item, array=True)
    return "\n".join(out).lstrip("\n") + "\n"


def _table(out: list[str], path: list[str], table: dict[str, Any]) -> None:
    out.append("")
    out.append("[" + ".".join(_key(p) for p in path) + "]")
    _body(out, path, table)


def _body(out: list[str], path: list[str], table: dict[str, Any], array: bool = False) -> None:
    for key, value in table.items():
        if not _is_table(value) or array:
            if _is_table(value):
                value = _inline(value)
                out.append(f"{_key(key)} = {value}")
            else:
                out.append(f"{_key(key)} = {_value(value)}")
    if not array:
        for key, value in table.items():
            if _is_table(value):
                _table(out, [*path, key], value)


def _is_table(v: Any) -> bool:
    return isinstance(v, dict)


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _inline(table: dict[str, Any]) -> str:
    return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in table.items()) + " }"


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if math.isnan(v):
            return "nan"
        return repr(v)
    if isinstance(v, str):
        if "\n" in v and "'''" not in v and not v.endswith("'"):
            # A literal multi-line string keeps maps readable; the newline after the opening
            # quotes is dropped by TOML, so the value round-trips exactly.
            return "'''\n" + v + "'''"
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_inline(x) if isinstance(x, dict) else _value(x) for x in v) + "]"
    if isinstance(v, dict):
        return _inline(v)
    raise TypeError(f"cannot write {type(v).__name__} as TOML")
