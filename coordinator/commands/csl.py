"""`tlswarm csl MODEL.json FORMULA`: CSL control synthesis on a CTMDP (values and policy)."""

from __future__ import annotations

import argparse
import json
import math

from tlswarm.agents.ctmdp.load import load_model
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError
from tlswarm.agents.ctmdp.synthesis import METHODS, SynthesisResult, synthesize

# Policies of models up to this many states are printed for every state.
_ALL_STATES = 16


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "csl",
        help="synthesise a policy for a CSL formula on a CTMDP (MODEL.json, .drn, .tra)",
        description=(
            "Evaluate a CSL formula (Pmax=? [safe U<=10 goal], Smax=? [a], P>=0.9 [F<=5 b], "
            "...) on a CTMDP and print the value at the initial state and the policy."
        ),
    )
    p.add_argument(
        "model",
        metavar="MODEL",
        help="the CTMDP: MODEL.json, Storm's MODEL.drn or PRISM's MODEL.tra (+ .lab, .sta)",
    )
    p.add_argument("formula", metavar="FORMULA", help="the CSL formula (quote it)")
    p.add_argument(
        "--epsilon", type=float, default=1e-6, help="error bound for U<=t (default 1e-6)"
    )
    p.add_argument(
        "--method",
        default="unif",
        help=f"U<=t method: {' or '.join(METHODS)} (default unif; discretise is the seed's)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=run)


def _human(result: SynthesisResult, model: CTMDP) -> str:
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


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.epsilon) and 0 < args.epsilon < 1):
        raise CTMDPError(f"--epsilon must be in (0, 1), got {args.epsilon:g}")
    model = load_model(args.model)
    result = synthesize(model, args.formula, epsilon=args.epsilon, method=args.method)
    if args.json:
        print(json.dumps(result.to_json(), allow_nan=False))
    else:
        print(_human(result, model))
    return 0
