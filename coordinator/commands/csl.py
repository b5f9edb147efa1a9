"""`tlswarm csl MODEL.json FORMULA`: CSL control synthesis on a CTMDP (values and policy)."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from tlswarm.coordinator.commands._args import (
    FORMULA_HELP,
    ArgumentError,
    positive_int,
    print_json,
    read_formula,
)
from tlswarm.core.errors import TlswarmError
from tlswarm.core.exits import BAD_INPUT, exit_code

if TYPE_CHECKING:  # the solvers (numpy) are imported when the command runs (fast --help)
    from tlswarm.agents.ctmdp.lite import LiteResult
    from tlswarm.agents.ctmdp.synthesis import SynthesisResult

# The methods of agents/ctmdp/synthesis.py's METHODS, listed here so `csl --help` imports no
# solver; run() checks the two agree.
_METHODS = ("unif", "discretise")

# Policies of models up to this many states are printed for every state.
_ALL_STATES = 16


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "csl",
        help="synthesise a policy for a CSL formula on a CTMDP (MODEL.json, .drn, .tra)",
        description=(
            "Evaluate a CSL formula (Pmax=? [safe U<=10 goal], Smax=? [a], P>=0.9 [F<=5 b], "
            "...) on a CTMDP and print the value at the initial state and the policy; with "
            "--specs, every specification of a file (one per line, '#' comments; e.g. "
            "examples/dice/specs.csl). Exit 0, or 1 when a state formula (a threshold such as "
            "P>=0.9 [...]) is false at the initial state; 2 for bad input."
        ),
    )
    p.add_argument(
        "model",
        metavar="MODEL",
        help="the CTMDP: MODEL.json, Storm's MODEL.drn or PRISM's MODEL.tra (+ .lab, .sta)",
    )
    p.add_argument(
        "formula",
        metavar="FORMULA",
        nargs="?",
        help=f"the CSL formula (quote it); {FORMULA_HELP}",
    )
    p.add_argument(
        "--specs",
        metavar="FILE",
        help="a file of CSL specifications, one per non-comment line (instead of FORMULA)",
    )
    p.add_argument(
        "--epsilon", type=float, default=1e-6, help="error bound for U<=t (default 1e-6)"
    )
    p.add_argument(
        "--method",
        default="unif",
        help=f"U<=t method: {' or '.join(_METHODS)} (default unif; discretise is the seed's)",
    )
    # The CTMDP layer's limits (agents/ctmdp/limits.py, README "Limits"); None = its default.
    p.add_argument(
        "--max-states", type=positive_int, metavar="N", help="model states (default 10,000,000)"
    )
    p.add_argument(
        "--max-transitions",
        type=positive_int,
        metavar="N",
        help="rate entries of the model (default 2,000,000)",
    )
    p.add_argument(
        "--max-steps",
        type=positive_int,
        metavar="N",
        help="uniformisation steps E*t of a U<=t (default 1,000,000)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=run)


def _human(result: SynthesisResult | LiteResult) -> str:
    v = result.value
    lines = [f"{result.formula}"]
    if isinstance(v, bool):
        lines.append(f"initial state {result.initial}: {'satisfied' if v else 'not satisfied'}")
    else:
        lines.append(f"value at initial state {result.initial}: {v:.10g}")
    if result.error_bound > 0:
        lines.append(f"error bound: {result.error_bound:.3g} (method {result.method})")
    lines.append(f"scheduler: {result.scheduler}")
    pol = result.policy
    if pol is not None:
        s = result.initial
        if pol.kind == "stationary" and len(pol.actions[0]) <= _ALL_STATES:
            # small models: the whole policy, as the seed prints Example 3.3's
            every = ", ".join(f"s{i}: {a}" for i, a in enumerate(pol.actions[0]))
            lines.append(f"policy (stationary): {every}")
        elif pol.kind == "stationary":
            lines.append(f"policy (stationary) at state {s}: {pol.action(s)}")
        else:
            lines.append(
                f"policy (piecewise in remaining time, {len(pol.actions)} pieces) at state {s}:"
            )
            for k, acts in enumerate(pol.actions[-8:], start=max(len(pol.actions) - 8, 0)):
                lo, hi = pol.breakpoints[k], pol.breakpoints[k + 1]
                lines.append(f"  remaining time in ({lo:.6g}, {hi:.6g}]: {acts[s]}")
    if result.nested:
        lines.append(f"nested operators with their own (reset) clocks: {len(result.nested)}")
    return "\n".join(lines)


def read_specs(path: str) -> list[tuple[int, str]]:
    """The specifications of a file with their line numbers: one per line, '#' comments."""
    try:
        with open(path, encoding="utf-8") as handle:
            lines = handle.read(1 << 20).splitlines()
    except OSError as error:
        raise ArgumentError(f"cannot read it ({error.strerror or error})", where=path) from None
    except UnicodeDecodeError:
        raise ArgumentError("not UTF-8 text", where=path) from None
    specs = [
        (n, line.strip())
        for n, line in enumerate(lines, start=1)
        if line.strip() and not line.strip().startswith("#")
    ]
    if not specs:
        raise ArgumentError("no specification in it (empty or only comments)", where=path)
    return specs


# A model file is read whole into memory (README "Limits").
MAX_MODEL_BYTES = 256 << 20


def check_model_file(path: str) -> object | None:
    """The front door for MODEL (and a .tra's .lab/.sta): readable, bounded, UTF-8 text, and
    for .json, JSON that does not nest past the parser's depth. The reader checks the rest.
    Returns the parsed JSON of a .json MODEL (None if it is not JSON, or not .json)."""
    import json

    main = Path(path)
    files = [main]
    if main.suffix == ".tra":
        files += [p for p in (main.with_suffix(".lab"), main.with_suffix(".sta")) if p.exists()]
    parsed: object | None = None
    for file in files:
        try:
            size = file.stat().st_size
            if size > MAX_MODEL_BYTES:
                raise ArgumentError(
                    f"the file has {size} bytes",
                    where=str(file),
                    expected=f"a model of at most {MAX_MODEL_BYTES >> 20} MB",
                )
            data = file.read_bytes()
        except OSError as error:
            raise ArgumentError(f"cannot read model {str(file)!r}: {error.strerror}") from None
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as error:
            line = data.count(b"\n", 0, error.start) + 1
            raise ArgumentError(
                f"not UTF-8 text (byte {error.start}, line {line})",
                where=str(file),
                expected="a UTF-8 text file",
            ) from None
        if file.suffix == ".json":
            try:
                parsed = json.loads(text)
            except RecursionError:
                raise ArgumentError(
                    "arrays or objects nested too deeply", where=str(file), expected="a model"
                ) from None
            except ValueError:
                pass  # the model reader reports bad JSON with its line and column
    return parsed if main.suffix == ".json" else None


def _holds(result: SynthesisResult | LiteResult) -> bool:
    """False only for a state formula (a threshold) false at the initial state."""
    return result.value is not False


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.epsilon) and 0 < args.epsilon < 1):
        from tlswarm.agents.ctmdp.model import CTMDPError

        raise CTMDPError(f"--epsilon must be in (0, 1), got {args.epsilon:g}")
    if (args.formula is None) == (args.specs is None):
        raise ArgumentError(
            "give FORMULA or --specs FILE", where="csl", expected="exactly one of the two"
        )
    single = args.specs is None
    specs = [(0, read_formula(args.formula))] if single else read_specs(args.specs)
    data = check_model_file(args.model)
    sizes = {
        k: v
        for k, v in (("max_states", args.max_states), ("max_transitions", args.max_transitions))
        if v is not None
    }
    steps = {} if args.max_steps is None else {"max_steps": args.max_steps}
    results: Sequence[SynthesisResult | LiteResult] | None = None
    if args.method == "unif" and data is not None and args.model.lower().endswith(".json"):
        # Small CTMCs without numpy (its import is most of a small query's time); the lite
        # path declines everything else, bad input included, and the solvers below answer.
        from tlswarm.agents.ctmdp.lite import lite_results

        texts = [text for _, text in specs]
        results = lite_results(args.model, data, texts, epsilon=args.epsilon, **sizes, **steps)
    if results is None:
        results = _solve(args, specs, sizes, steps, data)
    code = 0 if all(_holds(r) for r in results) else 1
    if args.json:
        if args.specs is None:
            print_json(results[0].to_json() | {"holds": _holds(results[0])})
        else:
            print_json(
                {
                    "model": args.model,
                    "specs": args.specs,
                    "results": [
                        r.to_json() | {"line": n, "holds": _holds(r)}
                        for (n, _), r in zip(specs, results, strict=True)
                    ],
                }
            )
    else:
        print("\n\n".join(_human(r) for r in results))
    return code


def _solve(
    args: argparse.Namespace,
    specs: list[tuple[int, str]],
    sizes: dict[str, int],
    steps: dict[str, int],
    data: object | None,
) -> list[SynthesisResult]:
    """Every specification by the solvers (numpy): the model read and checked (a MODEL.json
    from ``data``, the JSON the front door parsed, rather than read twice), then each
    formula, its errors located at its line of a --specs file."""
    # OpenBLAS's worker threads start (and spin) at numpy's import: ~0.1 s of CPU in a
    # process this short, and the products here are too small to gain from threads.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from tlswarm.agents.ctmdp.limits import MAX_TRANSITIONS, check_file
    from tlswarm.agents.ctmdp.load import load_model
    from tlswarm.agents.ctmdp.model import CTMDP
    from tlswarm.agents.ctmdp.synthesis import METHODS, synthesize

    assert tuple(METHODS) == _METHODS, "csl.py's _METHODS is out of date"
    single = args.specs is None
    path = Path(args.model)
    if data is not None and path.suffix.lower() == ".json":
        # load_model's steps for MODEL.json (the size limit, then from_json) on the parsed data
        check_file(path, sizes.get("max_transitions", MAX_TRANSITIONS))
        model = CTMDP.from_json(data, source=str(path), **sizes)
    else:
        model = load_model(args.model, **sizes)
    results = []
    for line, text in specs:
        try:
            results.append(
                synthesize(model, text, epsilon=args.epsilon, method=args.method, **steps)
            )
        except TlswarmError as error:
            if single or exit_code(error) != BAD_INPUT:
                raise
            # A specification's error is located at its line of the file.
            raise ArgumentError(str(error), where=f"{args.specs}:{line}") from None
    return results
