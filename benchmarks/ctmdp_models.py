"""Convert QVBS Markov automata and CTMCs (JANI, via stormpy) to DRN and MODEL.json files."""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tlswarm.agents.ctmdp.drn import read_drn

QUOTE = '"'
OUT = Path(__file__).resolve().parent / "ctmdp_models"


@dataclass(frozen=True)
class Instance:
    """One benchmark: a QVBS file, its constants, the time-bounded property and our t."""

    name: str
    path: str  # inside the QVBS checkout (benchmarks/...)
    constants: tuple[tuple[str, str], ...]
    prop: str  # the QVBS property name (a time-bounded reachability)
    t: float  # our time bound (values away from 0 and 1)
    opt: str = ""  # "max"/"min" to override the property's (where it gives 0)


# Chosen from the QVBS time-bounded reachability properties of Markov automata and CTMCs
# with under ~50k states; t is changed from the QVBS bound where that value is near 0 or 1.
INSTANCES = (
    Instance(
        "erlang-10-10",
        "benchmarks/ma/erlang/erlang.jani",
        (("K", "10"), ("R", "10")),
        "PmaxReachBound",
        3.0,
    ),
    Instance(
        "stream-10",
        "benchmarks/ma/stream/stream.jani",
        (("N", "10"),),
        "pr_underrun_tb",
        5.0,
        "max",
    ),
    Instance("ftwc-4", "benchmarks/ma/ftwc/ftwc.jani", (("N", "4"),), "PmaxReachBound", 1000.0),
    Instance(
        "bitcoin-20-6",
        "benchmarks/ma/bitcoin-attack/bitcoin-attack.jani",
        (("MALICIOUS", "20"), ("CD", "6")),
        "P_MWinMax",
        2880.0,
    ),
    Instance(
        "readers-writers-5",
        "benchmarks/ma/readers-writers/readers-writers.5.jani",
        (),
        "prtb_many_requests",
        100.0,
    ),
    Instance(
        "fms-3",
        "benchmarks/ma/flexible-manufacturing/flexible-manufacturing.3.jani",
        (),
        "M2Fail_Pb",
        5.0,
        "max",
    ),
    Instance(
        "dpm-4-4",
        "benchmarks/ma/dpm/dpm.jani",
        (("N", "4"), ("C", "4")),
        "PmaxQueuesFullBound",
        20.0,
    ),
    Instance("jobs-5-2", "benchmarks/ma/jobs/jobs.5-2.jani", (), "prhalfdone", 1.0),
    Instance("jobs-10-3", "benchmarks/ma/jobs/jobs.10-3.jani", (), "prhalfdone", 1.0),
    Instance(
        "philosophers-4",
        "benchmarks/ctmc/philosophers/philosophers.4.jani",
        (),
        "MaxPrReachDeadlockTB",
        5.0,
    ),
    Instance(
        "tandem-5",
        "benchmarks/ctmc/tandem/tandem.jani",
        (("c", "5"), ("T", "1000")),
        "first_queue",
        0.2,
    ),
    Instance(
        "cluster-2",
        "benchmarks/ctmc/cluster/cluster.jani",
        (("N", "2"), ("t", "20")),
        "qos1",
        50.0,
        "max",
    ),
    Instance(
        "embedded-2",
        "benchmarks/ctmc/embedded/embedded.jani",
        (("MAX_COUNT", "2"),),
        "failure_T",
        40000.0,
    ),
)


def _markovian_start(drn: str, model: object) -> str:
    """A CTMDP starts in one state: where the model's initial state is immediate, its init
    label moves to the first Markovian state its first choice reaches (Storm then answers
    for the same state)."""
    init = int(model.initial_states[0])  # type: ignore[attr-defined]
    markov = model.markovian_states if hasattr(model, "markovian_states") else None
    if markov is None or markov.get(init):
        return drn
    state = init
    while not markov.get(state):  # follow first choices through immediate states
        row = model.transition_matrix.get_row(model.transition_matrix.get_row_group_start(state))
        state = int(next(iter(row)).column)
    out = []
    for line in drn.splitlines():
        m = re.match(r"^state (\d+)\b", line)
        if m and int(m.group(1)) == init:
            line = re.sub(r" init\b", "", line)
        elif m and int(m.group(1)) == state:
            line += " init"
        out.append(line)
    return "\n".join(out) + "\n"


def convert(qvbs: Path, inst: Instance, out: Path) -> dict[str, object]:
    """Build the instance with stormpy, label goal (and safe) states, write NAME.drn and
    NAME.json (the DRN read by tlswarm's reader), return its index entry."""
    import stormpy
    import stormpy.io

    jani, props = stormpy.parse_jani_model(str(qvbs / inst.path))
    given = dict(inst.constants)
    for c in jani.constants:
        if not c.defined and c.name not in given:
            given[c.name] = str(int(inst.t)) if inst.t.is_integer() else repr(inst.t)  # bound
    text = ",".join(f"{k}={v}" for k, v in given.items())
    if text:
        jani, props = stormpy.instantiate_constants(jani, text, props)
    prop = next(p for p in props if p.get_name() == inst.prop)
    raw = prop.get_raw_formula()
    until = raw.subformula
    options = stormpy.BuilderOptions([raw])
    options.set_build_all_labels()
    options.set_build_choice_labels()
    start = time.perf_counter()
    model = stormpy.build_model(jani, options=options)
    build_s = time.perf_counter() - start
    goal = stormpy.model_checking(model, until.right_subformula).get_truth_values_vector()
    left = str(until.left_subformula)
    safe = None
    if left != "true":
        safe = stormpy.model_checking(model, until.left_subformula).get_truth_values_vector()
    tmp = out / f"{inst.name}.storm.drn"
    stormpy.io.export_to_drn(model, str(tmp))
    lines = tmp.read_text().splitlines()
    tmp.unlink()
    text = []
    for line in lines:
        m = re.match(r"^state (\d+)\b", line)
        if m:
            s = int(m.group(1))
            line += " goal" * bool(goal[s]) + (" safe" * bool(safe[s]) if safe else "")
        text.append(line)
    drn = _markovian_start("\n".join(text) + "\n", model)
    (out / f"{inst.name}.drn").write_text(drn)
    ctmdp = read_drn(drn, source=f"{inst.name}.drn")
    (out / f"{inst.name}.json").write_text(json.dumps(ctmdp.to_json(), separators=(",", ":")))
    opt = inst.opt or ("max" if "max" in str(raw).lower() else "min")
    storm_left = f"{QUOTE}safe{QUOTE}" if safe else "true"
    path_formula = f"{'safe' if safe else 'true'} U<={inst.t!r} goal"
    return {
        "name": inst.name,
        "source": f"QVBS {inst.path} {dict(inst.constants)} property {inst.prop}",
        "type": str(model.model_type).split(".")[-1],
        "storm_states": model.nr_states,
        "states": ctmdp.n_states,
        "pairs": ctmdp.n_pairs,
        "locally_uniform": ctmdp.nonuniform_state() is None,
        "formula": f"P{opt}=? [{path_formula}]",
        "storm_formula": f"P{opt}=? [{storm_left} U<={inst.t!r} {QUOTE}goal{QUOTE}]",
        "t": inst.t,
        "build_s": build_s,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("qvbs", type=Path, help="a checkout of the QVBS (github ahartmanns/qcomp)")
    ap.add_argument("--only", nargs="*", help="instance names")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    index = []
    for inst in INSTANCES:
        if args.only and inst.name not in args.only:
            continue
        try:
            entry = convert(args.qvbs, inst, args.out)
        except Exception as error:  # a model tlswarm cannot take: say why, go on
            print(f"{inst.name}: skipped: {error}", file=sys.stderr)
            continue
        print(json.dumps(entry))
        index.append(entry)
    (args.out / "index.json").write_text(json.dumps(index, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
