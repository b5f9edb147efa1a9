"""scLTL translation speed and DFA size, beside Spot's translation of the same formulas.

Run ``.venv/bin/python -m benchmarks.bench_translate [--quick] [--repeats N] [--fresh]``. Writes
``benchmarks/out/bench_translate.json`` and ``benchmarks/results/bench_translate.md``.
Families, each for n = 1..12 (issue 19 part 3): ``F p1 & ... & F pn`` (genltl ``--and-f``,
2^n states), sequencing ``F(p1 & F(p2 & ... F pn))``, until chains ``p1 U (p2 U (... U pn))``
(``--u-right``), and from Spot's ``genltl`` (``spot.gen``) the syntactically co-safe
families ``--u-left``, ``--ccj-alpha`` (2n propositions, so n <= 8, and by default n <= 6:
Spot takes 40 s at n = 8), ``--ccj-beta``, ``--ccj-beta-prime`` and ``--eil-gsi``. Each time
is the best of ``repeats`` fresh runs in this process (more for fast rows, up to half a
second a row), ours and Spot's interleaved round by round (two runs at most when the first
takes over a second, one over three); Spot runs
``translate(f, 'deterministic', 'complete', 'sbacc')``. A last table times whole
``tlswarm dfa --json`` processes beside a Python process running Spot and printing HOA.
Ours is ``to_dfa(parse(text))`` (parsed every run, as Spot parses its string). ``--fresh``
adds n = 1..3 of every family timed in new processes (3 a row: each imports both, warms each
side once, then interleaves rounds), where a tiny formula's fixed cost shows without the
in-process history of either side; ``--fresh-only`` writes just that table into the last
full run's results.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tlswarm.agents.logic.parser import parse
from tlswarm.agents.logic.translate import to_dfa

ROOT = Path(__file__).resolve().parents[1]
TARGET_SECONDS = 1.0  # the 256-state case (F p1 & ... & F p8)
FAST_ROW_SECONDS = 0.5  # rounds go on past --repeats while a row has taken less than this
FAST_ROW_ROUNDS = 100

try:  # Spot is a dev dependency; without it the Spot columns read n/a.
    import spot
except ImportError:  # pragma: no cover - depends on the environment
    spot = None


def conjunction(k: int) -> str:
    return " & ".join(f"F p{i}" for i in range(1, k + 1))


def sequence(k: int) -> str:
    text = f"F p{k}"
    for i in range(k - 1, 0, -1):
        text = f"F (p{i} & {text})"
    return text


def until_chain(k: int) -> str:
    text = f"p{k}"
    for i in range(k - 1, 0, -1):
        text = f"p{i} U ({text})"
    return text


def _genltl(name: str) -> Callable[[int], str]:
    def make(k: int) -> str:
        import spot.gen

        return our_text(spot.gen.ltl_pattern(getattr(spot.gen, name), k))

    return make


def our_text(f: object) -> str:
    """A Spot formula in our syntax (fully parenthesised; ``X[!]`` is our ``X``)."""
    kind = f.kindstr()  # type: ignore[attr-defined]
    if kind == "ap":
        return f.ap_name()  # type: ignore[attr-defined]
    if kind in ("tt", "ff"):
        return "true" if kind == "tt" else "false"
    args = [our_text(c) for c in f]  # type: ignore[attr-defined]
    unary = {"Not": "!", "X": "X ", "strong_X": "X ", "F": "F "}
    if kind in unary:
        return f"{unary[kind]}({args[0]})"
    binary = {"U": "U", "Implies": "->", "And": "&", "Or": "|"}
    return f" {binary[kind]} ".join(f"({a})" for a in args)


#: family -> (formula of n, largest n by default)
FAMILIES: dict[str, tuple[Callable[[int], str], int]] = {
    "conjunction": (conjunction, 12),
    "sequence": (sequence, 12),
    "until": (until_chain, 12),
    "u-left": (_genltl("LTL_U_LEFT"), 12),
    "ccj-alpha": (_genltl("LTL_CCJ_ALPHA"), 6),
    "ccj-beta": (_genltl("LTL_CCJ_BETA"), 12),
    "ccj-beta-prime": (_genltl("LTL_CCJ_BETA_PRIME"), 12),
    "eil-gsi": (_genltl("LTL_EIL_GSI"), 12),
}
GENLTL = {"u-left", "ccj-alpha", "ccj-beta", "ccj-beta-prime", "eil-gsi"}


def spot_text(text: str) -> str:
    # Our syntax is Spot's for these formulas; quote names so that no name reads as an operator.
    import re

    return re.sub(
        r"[A-Za-z_][A-Za-z0-9_]*",
        lambda m: m.group() if m.group() in {"F", "U", "X"} else f'"{m.group()}"',
        text,
    )


def best_times(fns: list[Callable[[], object]], repeats: int) -> tuple[list[float], list[object]]:
    """The best time (and last value) of each function over ``repeats`` rounds (more for a
    fast row), interleaved: each round runs every function once, so a load spike on the
    shared machine hits every side alike. A side whose best run is over a second is run
    twice at most, once if over three seconds (long runs vary less; repeating them would
    blow the time budget)."""
    best = [float("inf")] * len(fns)
    values: list[object] = [None] * len(fns)
    runs = [0] * len(fns)
    began = time.perf_counter()
    i = 0
    # Fast rows get more rounds (until the row has taken FAST_ROW_SECONDS, at most
    # FAST_ROW_ROUNDS): on the loaded box a best of 5 sub-millisecond runs is mostly noise.
    while i < repeats or (time.perf_counter() - began < FAST_ROW_SECONDS and i < FAST_ROW_ROUNDS):
        # The order alternates too: what runs right after the other side pays for its cache.
        for j in range(len(fns)) if i % 2 == 0 else reversed(range(len(fns))):
            if runs[j] and best[j] > (3.0 if runs[j] == 1 else 1.0):
                continue
            start = time.perf_counter()
            values[j] = fns[j]()
            best[j] = min(best[j], time.perf_counter() - start)
            runs[j] += 1
        i += 1
    return best, values


def measure(family: str, k: int, repeats: int) -> dict[str, object]:
    text = FAMILIES[family][0](k)
    # From the text on both sides (Spot parses its string too), with our parser called each
    # round: ``to_dfa(text)`` would reuse a remembered parse.
    fns: list[Callable[[], object]] = [lambda: to_dfa(parse(text))]
    if spot is not None:
        formula = spot_text(text)
        fns.append(lambda: spot.translate(formula, "deterministic", "complete", "sbacc"))
    times, values = best_times(fns, repeats)
    ours_s, dfa = times[0], values[0]
    row: dict[str, object] = {
        "family": family,
        "k": k,
        "formula": text,
        "states": dfa.num_states,
        "ours_s": ours_s,
        "spot_s": None,
        "spot_states": None,
        "ratio": None,
    }
    if spot is not None:
        spot_s, aut = times[1], values[1]
        row.update(spot_s=spot_s, spot_states=aut.num_states(), ratio=ours_s / spot_s)
    return row


#: What one fresh process runs: import both, warm each side once, then interleaved rounds
#: (which side goes first alternating) for ``FRESH_ROUNDS`` rounds or ``FRESH_SECONDS``.
_FRESH_CHILD = """
import json, sys, time
import spot
from tlswarm.agents.logic.parser import parse
from tlswarm.agents.logic.translate import to_dfa
text, formula, rounds, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
fns = [lambda: to_dfa(parse(text)),
       lambda: spot.translate(formula, "deterministic", "complete", "sbacc")]
for fn in fns:
    fn()
best = [float("inf")] * 2
began = time.perf_counter()
i = 0
while i < rounds and time.perf_counter() - began < seconds:
    for j in ((0, 1) if i % 2 == 0 else (1, 0)):
        start = time.perf_counter()
        fns[j]()
        best[j] = min(best[j], time.perf_counter() - start)
    i += 1
print(json.dumps({"ours_s": best[0], "spot_s": best[1], "rounds": i}))
"""
FRESH_ROUNDS = 200
FRESH_SECONDS = 1.0
FRESH_PROCESSES = 3  # per row; the row reports the median process
FRESH_MAX_K = 3


def fresh_row(family: str, k: int) -> dict[str, object]:
    """One row timed in ``FRESH_PROCESSES`` new Python processes (median ratio among them)."""
    import statistics
    import subprocess

    text = FAMILIES[family][0](k)
    runs = []
    for _ in range(FRESH_PROCESSES):
        out = subprocess.run(
            [
                sys.executable,
                "-c",
                _FRESH_CHILD,
                text,
                spot_text(text),
                str(FRESH_ROUNDS),
                str(FRESH_SECONDS),
            ],
            capture_output=True,
            text=True,
            check=True,
        )
        runs.append(json.loads(out.stdout))
    runs.sort(key=lambda r: r["ours_s"] / r["spot_s"])
    mid = runs[len(runs) // 2]
    return {
        "family": family,
        "k": k,
        "formula": text,
        "ours_s": mid["ours_s"],
        "spot_s": mid["spot_s"],
        "ratio": mid["ours_s"] / mid["spot_s"],
        "ratios": [r["ours_s"] / r["spot_s"] for r in runs],
        "rounds": statistics.median(r["rounds"] for r in runs),
    }


def cli_row(k: int) -> dict[str, object]:
    """Whole processes: ``tlswarm dfa --json`` beside Python + Spot translating and printing HOA."""
    import subprocess

    text = conjunction(k)
    exe = str(Path(sys.executable).with_name("tlswarm"))
    start = time.perf_counter()
    ours = subprocess.run([exe, "dfa", text, "--json"], capture_output=True, check=True)
    ours_s = time.perf_counter() - start
    row: dict[str, object] = {"k": k, "ours_s": ours_s, "bytes": len(ours.stdout), "spot_s": None}
    if spot is not None:
        code = (
            "import spot, sys; sys.stdout.write(spot.translate(sys.argv[1], 'deterministic', "
            "'complete', 'sbacc').to_str('hoa'))"
        )
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", code, text], capture_output=True, check=True)
        row["spot_s"] = time.perf_counter() - start
    return row


def markdown(result: dict) -> str:
    lines = [
        "# scLTL translation: tlswarm vs Spot",
        "",
        f"Command: `{result['command']}`  ",
        f"Machine: {result['machine']}  ",
        "Ours is `to_dfa(parse(text))`, Spot's `spot.translate(text, 'deterministic', "
        "'complete', 'sbacc')`: both from the formula's text, parsed every run. "
        f"Each time is the best of at least {result['repeats']} fresh runs in one process "
        f"(a fast row gets more rounds, up to {FAST_ROW_ROUNDS} or {FAST_ROW_SECONDS} s), ours and "
        "Spot's interleaved (one of each per round, which goes first alternating; a side over "
        "1 s is run twice at most, over 3 s once). "
        "`states` is our minimal DFA of good prefixes (accepting sink and rejecting sink "
        "included); `Spot states` is the size of Spot's deterministic complete automaton. "
        "`ours/Spot` < 1 means we are faster.",
        "",
        f"Target: the 256-state case (`F p1 & ... & F p8`) under {TARGET_SECONDS:.0f} s: "
        f"**{result['target']['seconds'] * 1e3:.1f} ms, "
        f"{'met' if result['target']['met'] else 'NOT met'}**.",
        "",
        "| family | n | states | Spot states | ours (ms) | Spot (ms) | ours/Spot |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in result["rows"]:
        spot_ms = "n/a" if r["spot_s"] is None else f"{r['spot_s'] * 1e3:.2f}"
        ratio = "n/a" if r["ratio"] is None else f"{r['ratio']:.2f}"
        spot_states = "n/a" if r["spot_states"] is None else str(r["spot_states"])
        lines.append(
            f"| {r['family']} | {r['k']} | {r['states']} | {spot_states} | "
            f"{r['ours_s'] * 1e3:.2f} | {spot_ms} | {ratio} |"
        )
    lines += [
        "",
        "Formulas: conjunction = `F p1 & ... & F pn`, sequence = `F (p1 & F (p2 & ... F pn))`, "
        "until = `p1 U (p2 U (... U pn))`; the others are Spot's `genltl --<family>=n` "
        "(`X[!]` read as our `X`).",
        "",
    ]
    if result.get("fresh"):
        lines += [
            f"Fresh processes (`--fresh`): each row in {FRESH_PROCESSES} new Python processes "
            "that import both, warm each side once, then interleave ours and Spot's runs "
            f"({FRESH_ROUNDS} rounds or {FRESH_SECONDS:g} s, which side goes first "
            "alternating); a cell is the best run of the process with the median ratio, "
            "`ratios` lists every process's."
            + (f" Command: `{result['fresh_command']}`." if result.get("fresh_command") else ""),
            "",
            "| family | n | ours (us) | Spot (us) | ours/Spot | ratios |",
            "| --- | ---: | ---: | ---: | ---: | --- |",
        ]
        for r in result["fresh"]:
            ratios = ", ".join(f"{x:.2f}" for x in r["ratios"])
            lines.append(
                f"| {r['family']} | {r['k']} | {r['ours_s'] * 1e6:.1f} | "
                f"{r['spot_s'] * 1e6:.1f} | {r['ratio']:.2f} | {ratios} |"
            )
        lines.append("")
        # The same rows in the long in-process run: how much slower each side was there.
        inproc = {(r["family"], r["k"]): r for r in result["rows"] if r["spot_s"]}
        pairs = [(inproc.get((r["family"], r["k"])), r) for r in result["fresh"]]
        pairs = [(a, b) for a, b in pairs if a is not None]
        if pairs:
            spot_x = [a["spot_s"] / b["spot_s"] for a, b in pairs]
            ours_x = [a["ours_s"] / b["ours_s"] for a, b in pairs]
            lines += [
                "On these rows the in-process table above took Spot "
                f"{min(spot_x):.2f}-{max(spot_x):.2f}x its fresh-process time and us "
                f"{min(ours_x):.2f}-{max(ours_x):.2f}x ours: for formulas this small the "
                "fresh-process ratios are the ones to quote.",
                "",
            ]
    if result.get("cli"):
        lines += [
            "Whole processes (`tlswarm dfa --json 'F p1 & ... & F pn'` against "
            "`python -c` importing Spot, translating and printing HOA):",
            "",
            "| n | tlswarm dfa --json (s) | JSON bytes | Python + Spot (s) |",
            "| ---: | ---: | ---: | ---: |",
        ]
        for c in result["cli"]:
            spot_s = "n/a" if c["spot_s"] is None else f"{c['spot_s']:.2f}"
            lines.append(f"| {c['k']} | {c['ours_s']:.2f} | {c['bytes']} | {spot_s} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench_translate")
    parser.add_argument("--quick", action="store_true", help="k up to 5, one repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--max-k", type=int, default=12, help="largest n (default 12)")
    parser.add_argument(
        "--fresh",
        action="store_true",
        help=f"also time n = 1..{FRESH_MAX_K} of every family in fresh processes",
    )
    parser.add_argument(
        "--fresh-only",
        action="store_true",
        help="only the fresh-process table (kept beside the last full run's results)",
    )
    args = parser.parse_args(argv)
    fresh: list[dict[str, object]] = []
    if args.fresh or args.fresh_only:
        if spot is None:
            parser.error("--fresh needs Spot")
        for family, (_, family_max) in FAMILIES.items():
            for k in range(1, min(family_max, FRESH_MAX_K) + 1):
                fresh.append(fresh_row(family, k))
                r = fresh[-1]
                print(f"fresh {family} {k}: {r['ratio']:.2f}", file=sys.stderr, flush=True)
        if args.fresh_only:
            return _write_fresh_only(fresh, argv)
    repeats = 1 if args.quick else max(1, args.repeats)
    max_k = 5 if args.quick else args.max_k
    rows = []
    for family, (_, family_max) in FAMILIES.items():
        if family in GENLTL and spot is None:
            continue  # the formulas come from spot.gen
        for k in range(1, min(family_max, max_k) + 1):
            rows.append(measure(family, k, repeats))
            print(f"{family} {k}: {rows[-1]['ours_s']:.4f} s", file=sys.stderr, flush=True)
    target_row = next((r for r in rows if r["family"] == "conjunction" and r["k"] == 8), None)
    if target_row is None:  # --quick: measure the target case anyway
        target_row = measure("conjunction", 8, 1)
    cli = [] if args.quick else [cli_row(k) for k in (10, 11)]
    spot_version = spot.version() if spot is not None else "absent"
    result = {
        "command": " ".join(
            ["python -m benchmarks.bench_translate", *(sys.argv[1:] if argv is None else argv)]
        ),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}, Spot {spot_version}",
        "repeats": repeats,
        "rows": rows,
        "cli": cli,
        "fresh": fresh,
        "target": {
            "case": target_row["formula"],
            "states": target_row["states"],
            "seconds": target_row["ours_s"],
            "met": target_row["ours_s"] < TARGET_SECONDS and target_row["states"] == 256,
        },
    }
    out = ROOT / "benchmarks" / "out"
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_translate.json").write_text(json.dumps(result, indent=2, sort_keys=True))
    results = ROOT / "benchmarks" / "results"
    results.mkdir(parents=True, exist_ok=True)
    (results / "bench_translate.md").write_text(markdown(result))
    print(markdown(result))
    return 0 if result["target"]["met"] else 1


def _write_fresh_only(fresh: list[dict[str, object]], argv: list[str] | None) -> int:
    """``--fresh-only``: the fresh table replaces the one in the last full run's results."""
    out = ROOT / "benchmarks" / "out"
    out.mkdir(parents=True, exist_ok=True)
    path = out / "bench_translate.json"
    result = json.loads(path.read_text()) if path.exists() else None
    if result is None:
        print("no full run to add to: run without --fresh-only first", file=sys.stderr)
        return 2
    result["fresh"] = fresh
    result["fresh_command"] = " ".join(
        ["python -m benchmarks.bench_translate", *(sys.argv[1:] if argv is None else argv)]
    )
    path.write_text(json.dumps(result, indent=2, sort_keys=True))
    (ROOT / "benchmarks" / "results" / "bench_translate.md").write_text(markdown(result))
    print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
