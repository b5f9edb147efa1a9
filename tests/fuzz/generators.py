"""Seeded generators of bad (and good) inputs for every command: formulas, files, flags, logs."""

from __future__ import annotations

import json
import math
import random
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from tests.fuzz.runner import REPO, Case

EXAMPLES = REPO / "examples"
SCENARIOS = sorted(
    p for p in [*EXAMPLES.glob("*.toml"), *EXAMPLES.glob("dice/*.toml")] if p.is_file()
)
MODELS = [*sorted(EXAMPLES.glob("ctmdp/*.json")), EXAMPLES / "dice" / "dice.json"]
SWEEPS = sorted(EXAMPLES.glob("sweeps/*.toml"))

# -- formulas ---------------------------------------------------------------------------------

FORMULA_TOKENS = [
    "F", "G", "X", "U", "R", "W", "M", "!", "&", "|", "->", "<->", "xor", "&&", "||", "[]",
    "<>", "(", ")", "true", "false", "1", "0", "a", "b", "c", "p1", "goal", "'x y'", '"q"',
    " ", "  ", "\t",
]  # fmt: skip
CSL_TOKENS = [
    "P", "S", "max", "min", "=?", ">=", "<=", ">", "<", "0.5", "1", "[", "]", "U", "F", "G",
    "X", "U<=", "F<=", "U[1,2]", "!", "&", "|", "(", ")", "a", "b", "goal", "safe", "true",
    "1e308", "1e-320", "nan", "inf", "-1", " ",
]  # fmt: skip
UNICODE = ["é", "∧", "□", "◇", "\u200b", "\U0001f916", "\x00", "\ufeff", "\ud7ff", "ß"]


def _props(rng: random.Random, n: int) -> list[str]:
    return [f"p{i}" for i in range(1, n + 1)]


def formula(rng: random.Random) -> str:
    """An scLTL-ish formula: token soup, a random tree, a growing family, deep or huge."""
    kind = rng.randrange(10)
    if kind == 0:
        return "".join(rng.choice(FORMULA_TOKENS) for _ in range(rng.randrange(1, 30)))
    if kind == 1:
        return _tree(rng, rng.randrange(1, 6))
    if kind == 2:  # deep nesting
        depth = rng.choice([100, 1000, 5000])
        op = rng.choice(["!", "F ", "X ", "(", "a & ", "a U "])
        tail = ")" * depth if op == "(" else ""
        return op * depth + "a" + tail
    if kind == 3:  # huge
        n = rng.choice([10_000, 200_000, 2_000_000])
        return " | ".join(["a"] * (n // 4))
    if kind == 4:  # growing families past the limits
        n = rng.choice([11, 12, 17, 25, 40])
        ps = _props(rng, n)
        return rng.choice([" & ".join(f"F {p}" for p in ps), " | ".join(ps), " U ".join(ps)])
    if kind == 5:
        return "".join(rng.choice(UNICODE + FORMULA_TOKENS) for _ in range(rng.randrange(1, 20)))
    if kind == 6:
        return rng.choice(["", " ", "@", "@-", "@missing.txt", "-", "--json", "F", "(", ")"])
    if kind == 7:
        return rng.choice(["G a", "F a -> G b", "a R b", "G F a", "a W b", "F (a M b)"])
    return _tree(rng, rng.randrange(2, 9))


def _tree(rng: random.Random, depth: int) -> str:
    if depth <= 0 or rng.random() < 0.2:
        return rng.choice(["a", "b", "c", "true", "false", "goal", "1", "0"])
    op = rng.choice(["!", "F", "X", "G", "&", "|", "U", "->", "<->", "R", "W", "M", "xor"])
    if op in ("!", "F", "X", "G"):
        return f"{op} ({_tree(rng, depth - 1)})"
    return f"({_tree(rng, depth - 1)}) {op} ({_tree(rng, depth - 1)})"


def csl(rng: random.Random) -> str:
    kind = rng.randrange(8)
    if kind == 0:
        return "".join(rng.choice(CSL_TOKENS) for _ in range(rng.randrange(1, 20)))
    if kind == 1:  # deep nesting
        depth = rng.choice([200, 1000, 3000])
        return rng.choice(
            [
                "Pmax=? [F " + "!" * depth + "b]",
                "Pmax=? [F " + "(" * depth + "b" + ")" * depth + "]",
                "Pmax=? [F " + "a & " * depth + "b]",
                "P>=0.5 [F " * depth + "b" + "]" * depth,
            ]
        )
    if kind == 2:
        bound = rng.choice(["1e308", "1e-320", "1e22", "1e5", "0", "-1", "inf", "nan", "1e400"])
        return rng.choice([f"Pmax=? [a U<={bound} b]", f"Pmin=? [F<={bound} b]"])
    if kind == 3:
        return rng.choice(["Smax=? [a]", "Pmax=? [F b]", "P>=0.9 [F<=5 b]", "Pmax=? [a U<=1 b]"])
    if kind == 4:
        return rng.choice(["", "@", "Pmax=?", "P>=2 [F b]", "P>=nan [F b]", "Rmax=? [F b]"])
    if kind == 5:
        return "Pmax=? [F<=1 " + " | ".join(["b"] * rng.choice([1000, 100_000])) + "]"
    if kind == 6:
        return "".join(rng.choice(UNICODE + CSL_TOKENS) for _ in range(rng.randrange(1, 15)))
    return f"Pmax=? [{rng.choice(['a', 'b', '!a'])} U<={rng.uniform(0, 5):.3g} b]"


# -- TOML -------------------------------------------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string for our purposes
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    """Enough TOML for the scenarios: top keys, tables, arrays of tables, inline values."""
    lines: list[str] = []
    tables = []
    for k, v in data.items():
        if isinstance(v, dict):
            tables.append((k, v, False))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.append((k, v, True))
        else:
            lines.append(f"{json.dumps(k)} = {_toml_value(v)}")
    for k, v, many in tables:
        for item in v if many else [v]:
            lines.append(f"[[{json.dumps(k)}]]" if many else f"[{json.dumps(k)}]")
            for kk, vv in item.items():
                lines.append(f"{json.dumps(kk)} = {_toml_value(vv)}")
    return "\n".join(lines) + "\n"


WEIRD = [
    None, -1, 0, 1, 2**63, -(2**63), 10**6, 10**12, 1e308, 5e-324, float("nan"), float("inf"),
    -0.0, "", "x", "é" * 10, [], [1, 2], [[[]]], {}, {"a": 1}, True, [1, "a"], "F a",
]  # fmt: skip


def _weird(rng: random.Random) -> Any:
    v = rng.choice(WEIRD)
    return v if v is not None else "\x00"


def _paths(data: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = []
    if isinstance(data, dict):
        for k, v in data.items():
            out.append((*prefix, k))
            out += _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out.append((*prefix, i))
            out += _paths(v, (*prefix, i))
    return out


def _mutate_tree(rng: random.Random, data: Any, extra_keys: list[str]) -> Any:
    paths = _paths(data)
    if not paths:
        return data
    path = rng.choice(paths)
    parent = data
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    op = rng.randrange(6)
    if op == 0:  # wrong type / out-of-range value
        parent[last] = _weird(rng)
    elif op == 1 and isinstance(parent, dict):  # missing key
        del parent[last]
    elif op == 2 and isinstance(parent, dict):  # unknown key
        parent[rng.choice(extra_keys)] = _weird(rng)
    elif op == 3:  # deeply nested value
        # Deeper than this, our own writer would recurse too far: _damage_text nests deeper.
        depth = rng.choice([20, 200, 400])
        parent[last] = _nested_list(depth) if rng.random() < 0.5 else _nested_dict(depth)
    elif op == 4:  # a huge number
        parent[last] = rng.choice([10**6, 10**9, 10**12, 2**63 - 1, 1e300, -(10**9)])
    else:
        parent[last] = rng.choice(["", "x" * rng.choice([1000, 100_000]), "é\u200b", "#"])
    return data


def _nested_list(depth: int) -> list[Any]:
    v: list[Any] = []
    for _ in range(depth):
        v = [v]
    return v


def _nested_dict(depth: int) -> dict[str, Any]:
    d: dict[str, Any] = {}
    for _ in range(depth):
        d = {"a": d}
    return d


def _load_toml(path: Path) -> dict[str, Any]:
    return tomllib.loads(path.read_text(encoding="utf-8"))


SPECIAL_SCENARIO_EDITS: list[Callable[[dict[str, Any]], None]] = [
    lambda d: d.__setitem__("robot", [1, 2]),
    lambda d: d.pop("robot", None),
    lambda d: d.__setitem__("robot", []),
    lambda d: d.__setitem__("robot", [dict(d["robot"][0])] * 2000) if d.get("robot") else None,
    lambda d: d.setdefault("sensing", {}).__setitem__("range", 10**6),
    lambda d: d.setdefault("sensing", {}).__setitem__("range", 10**12),
    lambda d: d.setdefault("run", {}).__setitem__("name", "n" * 50_000_000),
    lambda d: d.setdefault("run", {}).__setitem__("max_ticks", -1),
    lambda d: d.setdefault("run", {}).__setitem__("seed", 2**63),
    lambda d: d.setdefault("run", {}).__setitem__("control_period", 1e308),
    lambda d: d.setdefault("world", {}).__setitem__("map", "#" + "." * 100_000 + "#"),
    lambda d: d.setdefault("world", {}).__setitem__(
        "map", "\n".join(["." * 3000] * 3000)
    ),
    lambda d: [r.__setitem__("task", " & ".join(f"F p{i}" for i in range(17))) for r in d.get("robot", []) if isinstance(r, dict)],  # noqa: E501
    lambda d: [r.__setitem__("start", [10**9, 10**9]) for r in d.get("robot", []) if isinstance(r, dict)],  # noqa: E501
    lambda d: [r.__setitem__("comm_range", 1e308) for r in d.get("robot", []) if isinstance(r, dict)],  # noqa: E501
]  # fmt: skip

SCENARIO_KEYS = ["bogus", "range", "task", "seed", "map", "robot", "labels", "noise", "doors"]


def scenario_bytes(rng: random.Random) -> bytes:
    """A scenario: a mutation of an example (typed edits, special cases, or text damage)."""
    source = rng.choice(SCENARIOS)
    kind = rng.randrange(10)
    if kind <= 4:
        data = _load_toml(source)
        for _ in range(rng.randrange(1, 3)):
            data = _mutate_tree(rng, data, SCENARIO_KEYS)
        return _render(data, source)
    if kind == 5 and rng.random() < 0.2:  # 10^6 robots: refused at once, not after minutes
        return source.read_bytes() + b'\n[[robot]]\nstart = [1, 1]\ntask = "F a"\n' * 10**6
    if kind <= 6:
        data = _load_toml(source)
        rng.choice(SPECIAL_SCENARIO_EDITS)(data)
        return _render(data, source)
    text = source.read_bytes()
    return _damage_text(rng, text)


def _render(data: dict[str, Any], source: Path) -> bytes:
    try:
        return to_toml(data).encode("utf-8", "surrogatepass")
    except (TypeError, RecursionError):
        return source.read_bytes()


def _damage_text(rng: random.Random, text: bytes) -> bytes:
    op = rng.randrange(7)
    if op == 0:
        i = rng.randrange(len(text))
        return text[:i]
    if op == 1:
        b = bytearray(text)
        for _ in range(rng.randrange(1, 8)):
            b[rng.randrange(len(b))] = rng.randrange(256)
        return bytes(b)
    if op == 2:
        return text + b"\nx = " + b"[" * 5000 + b"]" * 5000 + b"\n"
    if op == 3:
        return text + b"\ny = " + b"{a = " * 3000 + b"1" + b"}" * 3000 + b"\n"
    if op == 4:
        return b"\xff\xfe" + text
    if op == 5:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 400)))
    return text.replace(b"=", b"", 1)


# -- other files ------------------------------------------------------------------------------


def model_bytes(rng: random.Random) -> bytes:
    source = rng.choice(MODELS)
    data = json.loads(source.read_text(encoding="utf-8"))
    kind = rng.randrange(10)
    if kind == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
    if kind == 1:
        data["description"] = "caf\xe9"
        return json.dumps(data, ensure_ascii=False).encode("latin-1")
    if kind == 2:
        rate = rng.choice([1e308, 5e-324, 2.0**63, 1e300, 1e49, 0.0, -1.0, float("nan")])
        for t in data["transitions"]:
            if rng.random() < 0.5:
                t["rate"] = rate
        return json.dumps(data).encode()
    if kind == 3:
        data["states"] = rng.choice([10**12, 10**9, 0, -1, 2**63, 1.5, "4"])
        return json.dumps(data).encode()
    if kind == 4:
        data["initial"] = rng.choice([-1, 10**9, "0", None, 1.5])
        return json.dumps(data).encode()
    if kind == 5:
        depth = rng.choice([100, 1000, 100_000])
        return b'{"states": ' + b"[" * depth + b"]" * depth + b"}"
    if kind == 6:
        return _damage_text(rng, json.dumps(data).encode())
    return json.dumps(_mutate_tree(rng, data, ["bogus", "rate", "labels", "actions"])).encode(
        errors="surrogatepass"
    )


def trace_bytes(rng: random.Random) -> bytes:
    kind = rng.randrange(9)
    if kind == 0:
        steps = [[rng.choice(["a", "b", "c"]) for _ in range(rng.randrange(3))] for _ in range(20)]
        return json.dumps(steps).encode()
    if kind == 1:
        return json.dumps([["a"]] * rng.choice([10**5, 10**6])).encode()
    if kind == 2:
        depth = rng.choice([100, 1000, 100_000])
        return b"[" * depth + b"]" * depth
    if kind == 3:
        return rng.choice([b"", b"{}", b"1", b'"a"', b"[1]", b"[[1]]", b"[null]", b"[[null]]"])
    if kind == 4:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
    if kind == 5:
        return json.dumps([["é", "\u0000", "a b", "F", ""]]).encode()
    if kind == 6:
        return b"[[" + b'"a",' * 1_000_000 + b'"a"]]'
    if kind == 7:
        return b"\xff[]"
    return json.dumps([[f"p{i}" for i in range(40)]]).encode()


def map_bytes(rng: random.Random) -> bytes:
    kind = rng.randrange(8)
    if kind == 0:
        return b"#####\n#a.b#\n#####\n"
    if kind == 1:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
    if kind == 2:
        n = rng.choice([1000, 6000])
        return ("\n".join(["." * n] * n)).encode()
    if kind == 3:
        return b"#.\n#..\n"
    if kind == 4:
        return b""
    if kind == 5:
        return "#é.#\n".encode()
    if kind == 6:
        return ("." * 10_000_000).encode()
    rows = [
        "".join(rng.choice("#....abAZ?") for _ in range(rng.randrange(1, 12)))
        for _ in range(rng.randrange(1, 10))
    ]
    return "\n".join(rows).encode()


def sweep_bytes(rng: random.Random) -> bytes:
    source = rng.choice(SWEEPS)
    kind = rng.randrange(5)
    if kind <= 2:
        data = _load_toml(source)
        for _ in range(rng.randrange(1, 3)):
            data = _mutate_tree(rng, data, ["bogus", "seeds", "grid", "jobs", "robots"])
        return _render(data, source)
    if kind == 3:
        data = _load_toml(source)
        data.setdefault("sweep", {})["seeds"] = list(range(rng.choice([10**4, 10**6])))
        return _render(data, source)
    return _damage_text(rng, source.read_bytes())


def mcap_bytes(rng: random.Random, base: bytes) -> bytes:
    """A damaged log: bits flipped, truncated, a chunk zeroed, or bytes appended."""
    b = bytearray(base)
    op = rng.randrange(6)
    if op in (0, 1):
        for _ in range(rng.choice([1, 2, 4, 16])):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif op == 2:
        b = b[: rng.randrange(len(b))]
    elif op == 3:
        i = rng.randrange(len(b))
        n = rng.choice([8, 64, 512, 4096])
        b[i : i + n] = bytes(min(n, len(b) - i))
    elif op == 4:
        b = b[:8] + bytes(rng.randrange(256) for _ in range(100)) + b[8:]
    else:
        i = rng.randrange(len(b))
        b[i] = rng.randrange(256)
    return bytes(b)


# -- cases per command ------------------------------------------------------------------------


def _formula_arg(rng: random.Random, text: str) -> tuple[tuple[str, ...], dict[str, bytes]]:
    """The formula as an argument, or (sometimes, and always when it is huge) as @FILE."""
    if len(text) > 100_000 or "\x00" in text or rng.random() < 0.2:
        return ("@f.txt",), {"f.txt": text.encode("utf-8", "surrogatepass")}
    return (text,), {}


def _limit_flags(rng: random.Random) -> tuple[str, ...]:
    r = rng.random()
    if r < 0.7:
        return ()
    flag = rng.choice(["--max-states", "--max-propositions"])
    return (flag, rng.choice(["0", "-1", "1", "x", "100", "99999999999", "30"]))


def gen_dfa(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    args, files = _formula_arg(rng, formula(rng))
    out = rng.choice([(), ("--json",), ("--dot",)])
    return Case("dfa", (*args, *out, *_limit_flags(rng)), files)


def gen_monitor(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    text = formula(rng) if rng.random() < 0.5 else rng.choice(["F (a & F b)", "G a", "a U b"])
    args, files = _formula_arg(rng, text)
    files["t.json"] = trace_bytes(rng)
    return Case("monitor", (*args, "--trace", "t.json", *_limit_flags(rng)), files)


def gen_plan(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    text = formula(rng) if rng.random() < 0.5 else rng.choice(["F a & F b", "F (a & F b)"])
    args, files = _formula_arg(rng, text)
    if rng.random() < 0.25:
        files["s.toml"] = scenario_bytes(rng)
        extra = ("--robot", rng.choice(["0", "1", "-1", "999999"])) if rng.random() < 0.5 else ()
        return Case("plan", (*args, "--scenario", "s.toml", *extra, *_limit_flags(rng)), files)
    files["m.txt"] = map_bytes(rng)
    start = rng.choice(["1,1", "1,2", "0,0", "-1,5", "x", "1,1,1", "99999999999999,1", " 1 , 3 "])
    return Case("plan", (*args, "--map", "m.txt", "--start", start, *_limit_flags(rng)), files)


def gen_project(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    text = formula(rng) if rng.random() < 0.5 else "F a & F b"
    args, files = _formula_arg(rng, text)
    alph = rng.choice(
        [["r1=a", "r2=b"], ["r1=a,b"], ["=a"], ["r1="], ["r1=a", "r1=b"], [f"r{i}=a" for i in range(40)],  # noqa: E501
         ["r1=" + ",".join(f"e{i}" for i in range(30))], ["r1=é"]]
    )  # fmt: skip
    flags = [x for a in alph for x in ("--alphabet", a)]
    return Case("project", (*args, *flags), files)


def gen_synth(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    text = formula(rng) if rng.random() < 0.6 else "G (r -> F g)"
    args, files = _formula_arg(rng, text)
    inputs = rng.choice(["r", "", "a,b", ",", "é", ",".join(f"i{k}" for k in range(20)), "F"])
    extra: tuple[str, ...] = ()
    if rng.random() < 0.3:
        files["m.txt"] = map_bytes(rng)
        extra = ("--map", "m.txt", "--start", rng.choice(["1,1", "0,0", "x"]))
    return Case("synth", (*args, "--inputs", inputs, *extra), files)


def gen_csl(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    files = {"m.json": model_bytes(rng) if rng.random() < 0.6 else rng.choice(MODELS).read_bytes()}
    text = csl(rng) if rng.random() < 0.7 else "Pmax=? [F<=1 b]"
    args, more = _formula_arg(rng, text)
    files |= more
    extra: tuple[str, ...] = ()
    if rng.random() < 0.3:
        extra = ("--epsilon", rng.choice(["1e-300", "0", "1", "nan", "-1", "1e-6", "x"]))
    if rng.random() < 0.15:
        extra += ("--method", rng.choice(["discretise", "bogus", ""]))
    return Case("csl", ("m.json", *args, *extra), files)


def _log_case(command: str, rng: random.Random, ctx: dict[str, bytes]) -> Case:
    base = ctx["log"] if rng.random() < 0.7 else ctx["golden"]
    data = mcap_bytes(rng, base) if rng.random() < 0.9 else base
    files = {"run.mcap": data}
    if command == "info":
        return Case("info", ("run.mcap", *rng.choice([(), ("--json",)])), files)
    if command == "check":
        text = rng.choice(["F a", "F dropoff", formula(rng)])
        args, more = _formula_arg(rng, text)
        return Case("check", ("run.mcap", *args), files | more)
    if command == "replay":
        robot = rng.choice([("--robot", "0"), ("--robot", "0"), ("--robot", "5"), ()])
        return Case("replay", ("run.mcap", *robot, *rng.choice([(), ("--json",)])), files)
    out = rng.choice(["out.rrd", "missing/out.rrd", "run.mcap.d"])
    return Case("view", ("run.mcap", "-o", out), files)


def gen_run_check(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    files = {"s.toml": scenario_bytes(rng)}
    extra: list[str] = []
    for flag, values in [
        ("--seed", ["-1", "0", "2" + "0" * 30, "x", "9223372036854775808"]),
        ("--max-ticks", ["-1", "0", "1", "99999999999999999999"]),
        ("--out", ["file.txt", "runs", "/proc/1/x"]),
        ("--log", ["dir", "a.mcap", "file.txt/x.mcap"]),
        ("--max-robots", ["0", "-1", "1", "x", "100000"]),
    ]:
        if rng.random() < 0.15:
            extra += [flag, rng.choice(values)]
    files["file.txt"] = b"x"
    return Case("run", ("s.toml", "--check", *extra, *rng.choice([(), ("--json",)])), files)


def gen_sweep(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    files = {"sw.toml": sweep_bytes(rng)}
    extra = ("--jobs", rng.choice(["0", "-1", "1", "x"])) if rng.random() < 0.2 else ()
    return Case("sweep", ("sw.toml", "--dry-run", *extra, *rng.choice([(), ("--json",)])), files)


def gen_world(rng: random.Random, ctx: dict[str, bytes]) -> Case:
    args: list[str] = []
    if rng.random() < 0.8:
        args += [
            "--size",
            rng.choice(
                ["10x10", "0x0", "1x1", "x", "100000x100000", "5x99999999", "-3x4", "30x40"]
            ),
        ]
    if rng.random() < 0.4:
        args += ["--rooms", rng.choice(["0", "-1", "3", "1000000"])]
    if rng.random() < 0.4:
        args += ["--requests", rng.choice(["a=1", "a=0", "a=-1", "=1", "a=1000000", "A=1", "a"])]
    if rng.random() < 0.3:
        args += ["--seed", rng.choice(["-1", "0", "2" + "0" * 30])]
    if rng.random() < 0.2:
        args += ["--robots", rng.choice(["0", "1", "-1", "1000000", "3"])]
    if rng.random() < 0.15:
        args += ["--comm-range", rng.choice(["nan", "-1", "1e308", "inf"])]
    if rng.random() < 0.15:
        args += ["--types", rng.choice(["0", "30", "-1"])]
    return Case("world", tuple(args), {})


GENERATORS: dict[str, Callable[[random.Random, dict[str, bytes]], Case]] = {
    "dfa": gen_dfa,
    "monitor": gen_monitor,
    "plan": gen_plan,
    "project": gen_project,
    "synth": gen_synth,
    "csl": gen_csl,
    "check": lambda r, c: _log_case("check", r, c),
    "info": lambda r, c: _log_case("info", r, c),
    "replay": lambda r, c: _log_case("replay", r, c),
    "view": lambda r, c: _log_case("view", r, c),
    "run --check": gen_run_check,
    "sweep --dry-run": gen_sweep,
    "world": gen_world,
}


def cases(command: str, seed: int, count: int, ctx: dict[str, bytes]) -> Iterator[Case]:
    """``count`` cases for ``command``, the same for the same seed (CI is reproducible)."""
    rng = random.Random(f"{command}:{seed}")
    for i in range(count):
        case = GENERATORS[command](rng, ctx)
        yield Case(case.command, case.args, case.files, case.stdin, f"{command}#{seed}.{i}")
