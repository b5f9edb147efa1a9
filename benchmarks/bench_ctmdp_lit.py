"""QVBS CTMDPs (converted Markov automata, CTMCs): tlswarm csl, Storm and a scipy ODE solve."""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tlswarm.agents.ctmdp.model import CTMDP
from tlswarm.agents.ctmdp.synthesis import synthesize

HERE = Path(__file__).resolve().parent
MODELS = HERE / "ctmdp_models"
OUT_JSON = HERE / "out" / "bench_ctmdp_lit.json"
OUT_MD = HERE / "results" / "bench_ctmdp_lit.md"
EPS = 1e-6

# Storm in a child process: its import and the DRN parse are timed apart from the check.
STORM_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import stormpy
t1 = time.perf_counter()
model = stormpy.build_model_from_drn(sys.argv[1])
t2 = time.perf_counter()
prop = stormpy.parse_properties(sys.argv[2])[0]
walls, cpus = [], []
for _ in range(int(sys.argv[3])):
    s, c = time.perf_counter(), time.process_time()
    res = stormpy.model_checking(model, prop, only_initial_states=True)
    walls.append(time.perf_counter() - s)
    cpus.append(time.process_time() - c)
value = res.get_value(model.initial_states[0])
print(json.dumps({"value": value, "check_s": min(walls), "check_cpu_s": min(cpus),
                  "extra_s": sum(walls[1:]), "extra_cpu_s": sum(cpus[1:]),
                  "import_s": t1 - t0, "parse_s": t2 - t1}))
"""


def miller_rhs(model: CTMDP, goal: np.ndarray, safe: np.ndarray, maximise: bool):
    """Miller's equation dv/dr = opt_a (R_a v - E_a v(s)) on safe non-goal states, written
    from the model's arrays alone (not from tlswarm's solvers): the independent oracle."""
    rates = model.rates.tocsr()
    exit_ = model.exit_rates
    src = model.pair_state
    starts = model.pair_ptr[:-1]
    und = safe & ~goal
    reduce = np.maximum.reduceat if maximise else np.minimum.reduceat

    def rhs(_r: float, x: np.ndarray) -> np.ndarray:
        v = np.where(goal, 1.0, np.where(und, x, 0.0))
        g = rates @ v - exit_ * v[src]
        d = reduce(g, starts)
        return np.where(und, d, 0.0)

    return rhs


def ode(model: CTMDP, goal, safe, t: float, maximise: bool, rtol: float, atol: float) -> dict:
    from scipy.integrate import solve_ivp

    rhs = miller_rhs(model, goal, safe, maximise)
    x0 = goal.astype(np.float64)
    start, c = time.perf_counter(), time.process_time()
    sol = solve_ivp(rhs, (0.0, t), x0, method="DOP853", rtol=rtol, atol=atol)
    secs = time.perf_counter() - start
    cpu = time.process_time() - c
    return {
        "value": float(sol.y[model.initial, -1]),
        "s": secs,
        "cpu_s": cpu,
        "nfev": int(sol.nfev),
    }


# The children run as on a user's machine: with bytecode caches (pip writes them at install;
# this box's sessions set PYTHONDONTWRITEBYTECODE, which left the editable tree without any
# and cost every `tlswarm csl` ~60 ms of compiling its own modules), one warm-up run first.
CHILD_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def timed(cmd: list[str], repeats: int) -> tuple[float, float, str]:
    """A command's best wall and CPU (user + system) seconds over the repeats, after one
    warm-up run, and its last stdout."""
    walls, cpus = [], []
    out = ""
    for k in range(repeats + 1):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True, check=True, env=CHILD_ENV)
        if k == 0:
            continue
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
        out = done.stdout
    return min(walls), min(cpus), out


# The small models of issues 17 and 19 (`tlswarm csl` within 0.3 s whole process).
SMALL = (
    ("examples/ctmdp/example_3_2.json", "Pmax=? [F<=1 b]"),
    ("examples/ctmdp/grid_5x5.json", "Pmax=? [!avoid U<=5 goal]"),
)


def small_runs(repeats: int) -> list[dict]:
    """`tlswarm csl` on the small examples, whole process, best of max(repeats, 5)."""
    exe = Path(sys.executable).with_name("tlswarm")
    out = []
    for model, formula in SMALL:
        path = HERE.parent / model
        wall, cpu, _ = timed([str(exe), "csl", str(path), formula], max(repeats, 5))
        states = json.loads(path.read_text())["states"]
        out.append(
            {
                "model": model,
                "formula": formula,
                "states": states,
                "wall_s": wall,
                "cpu_s": cpu,
                "lite": lite_path(path, formula),
            }
        )
    return out


def python_floor(repeats: int) -> dict:
    """`python -c pass` and `python -c 'import numpy'`: what any Python CLI pays to start."""
    bare = timed([sys.executable, "-c", "pass"], max(repeats, 5))
    numpy_ = timed([sys.executable, "-c", "import numpy"], max(repeats, 5))
    return {
        "pass_wall_s": bare[0],
        "pass_cpu_s": bare[1],
        "numpy_wall_s": numpy_[0],
        "numpy_cpu_s": numpy_[1],
    }


def lite_path(model_path: Path, formula: str) -> bool:
    """Whether `tlswarm csl` answers this query by its numpy-free path (agents/ctmdp/lite.py)."""
    from tlswarm.agents.ctmdp.lite import lite_results

    data = json.loads(model_path.read_text())
    return lite_results(str(model_path), data, [formula], epsilon=EPS) is not None


# scipy's tolerances tried for the matched comparison (atol = rtol / 100), loosest first.
LADDER = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11)


def matched_ode(
    model: CTMDP, goal, safe, t: float, maximise: bool, ref: float, err_ours: float, repeats: int
) -> dict:
    """scipy at the same or tighter error than ours: the loosest tolerance of LADDER whose
    error against the reference is at most |ours - ref| (the tightest if none is), timed
    best of the repeats."""
    pick = None
    for rtol in LADDER:
        run = ode(model, goal, safe, t, maximise, rtol, rtol * 1e-2)
        if abs(run["value"] - ref) <= err_ours:
            pick = rtol
            break
    found = pick is not None
    rtol = pick if pick is not None else LADDER[-1]
    runs = [ode(model, goal, safe, t, maximise, rtol, rtol * 1e-2) for _ in range(repeats)]
    best = min(runs, key=lambda r: r["cpu_s"])
    return best | {
        "rtol": rtol,
        "err": abs(best["value"] - ref),
        "as_tight": found,
        "s": min(r["s"] for r in runs),
    }


def cli_run(model_path: Path, formula: str, repeats: int) -> dict:
    """Whole-process `tlswarm csl`: wall and CPU (user + system) seconds, best of repeats."""
    exe = Path(sys.executable).with_name("tlswarm")
    cmd = [str(exe), "csl", str(model_path), formula, "--json", "--epsilon", repr(EPS)]
    wall, cpu, out = timed(cmd, repeats)
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "value": json.loads(out)["value"],
        "lite": lite_path(model_path, formula),
    }


def storm_run(drn: Path, formula: str, repeats: int, timeout: float) -> dict:
    start = time.perf_counter()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        done = subprocess.run(
            [sys.executable, "-c", STORM_CHILD, str(drn), formula, str(repeats)],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=CHILD_ENV,
        )
    except subprocess.TimeoutExpired:
        return {"error": f"timeout (>{timeout:g} s)"}
    wall = time.perf_counter() - start
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1][:120]}
    res = json.loads(done.stdout.strip().splitlines()[-1])
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    # one process answering once, as `tlswarm csl` does: the repeated checks taken out
    res["process_s"] = wall - res.pop("extra_s")
    res["process_cpu_s"] = cpu - res.pop("extra_cpu_s")
    res["warnings"] = sum("unreliable" in ln.lower() for ln in done.stderr.splitlines())
    return res


def bench(entry: dict, repeats: int, storm_timeout: float) -> dict:
    name = entry["name"]
    path = MODELS / f"{name}.json"
    t0 = time.perf_counter()
    model = CTMDP.load(path)
    load_s = time.perf_counter() - t0
    formula = entry["formula"]
    best = best_cpu = math.inf
    res = None
    for _ in range(repeats):
        s, c = time.perf_counter(), time.process_time()
        res = synthesize(model, formula, epsilon=EPS)
        best = min(best, time.perf_counter() - s)
        best_cpu = min(best_cpu, time.process_time() - c)
    assert res is not None
    goal = model.labels["goal"]
    safe = model.labels.get("safe", np.ones(model.n_states, dtype=bool))
    maximise = formula.startswith("Pmax")
    t = float(entry["t"])
    ref = ode(model, goal, safe, t, maximise, 1e-12, 1e-14)
    # scipy at a tolerance comparable to ours: its error is measured against the reference
    fast = ode(model, goal, safe, t, maximise, 1e-7, 1e-9)
    err_ours = abs(float(res.value) - ref["value"])
    matched = matched_ode(model, goal, safe, t, maximise, ref["value"], err_ours, repeats)
    row = {
        **entry,
        "load_s": load_s,
        "synth_s": best,
        "synth_cpu_s": best_cpu,
        "value": float(res.value),
        "error_bound": res.error_bound,
        "cli": cli_run(path, formula, repeats),
        "storm": storm_run(MODELS / f"{name}.drn", entry["storm_formula"], repeats, storm_timeout),
        "ode_ref": ref,
        "ode": fast,
        "ode_matched": matched,
    }
    row["err_ours"] = err_ours
    row["err_ode"] = abs(fast["value"] - ref["value"])
    return row


LOAD: list[str] = []


def _load() -> str:
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def _ratio(num: float | None, den: float) -> str:
    return "-" if num is None or den <= 0 else f"{num / den:.3g}x"


def fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}g}"


def _gm(values: list[float]) -> float:
    return math.exp(sum(math.log(v) for v in values) / len(values)) if values else math.nan


def write(rows: list[dict], argv: list[str], floor: dict) -> None:
    OUT_JSON.parent.mkdir(parents=True, exist_ok=True)
    OUT_JSON.write_text(
        json.dumps({"argv": argv, "rows": rows, "load": LOAD, "floor": floor}, indent=1)
    )
    lines = [
        "# Literature CTMDPs (QVBS): tlswarm csl, Storm, scipy's ODE solve of Miller's equation",
        "",
        "Models: QVBS Markov automata and CTMCs converted by `benchmarks/ctmdp_models.py`"
        " (stormpy builds the JANI model, exports DRN; tlswarm's DRN reader eliminates the"
        " immediate states into late joint choices, giving a locally uniform CTMDP, written"
        " as MODEL.json). Query `P=? [F<=t goal]` at eps = 1e-6. Storm: stormpy 2.0 on the"
        " same DRN (the original MA/CTMC, its default precision). ODE ref: scipy DOP853 at"
        " rtol 1e-12, atol 1e-14 on Miller's equation written from the model's arrays"
        " (independent of tlswarm's solvers); every error below is against it.",
        "",
        f"Command: `.venv/bin/python -m benchmarks.bench_ctmdp_lit {' '.join(argv)}`. Machine:"
        f" {platform.node()} (the shared 2-core box, loaded by other sessions), Python"
        f" {platform.python_version()}. Load average (1, 5, 15 min) at the start {LOAD[0]},"
        f" at the end {LOAD[1]}.",
        "",
        "## Whole process: `tlswarm csl` against Storm's",
        "",
        "One answer each, best of the repeats after a warm-up run, with bytecode caches (as"
        " installed). `tlswarm csl`: start-up, JSON load, synthesis, output; path `lite` is"
        " the numpy-free path (agents/ctmdp/lite.py: small CTMCs), `numpy` the solvers. Storm:"
        " its child's import of stormpy, DRN parse and the first check (the repeated checks"
        " taken out). CPU = user + system (less moved by the box's load than wall). Ceiling:"
        " Storm's process CPU over `python -c pass`'s, the most any Python CLI could reach.",
        "",
        "| model | states | pairs | path | csl wall s | csl cpu s | Storm wall s | Storm cpu s"
        " | Storm / ours (wall) | Storm / ours (cpu) | ceiling (cpu) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    ok = [r for r in rows if "process_s" in r["storm"]]
    for r in rows:
        st, cli = r["storm"], r["cli"]
        lines.append(
            f"| {r['name']} | {r['states']} | {r['pairs']} | {'lite' if cli['lite'] else 'numpy'}"
            f" | {fmt(cli['wall_s'])} | {fmt(cli['cpu_s'])} | {fmt(st.get('process_s'))}"
            f" | {fmt(st.get('process_cpu_s'))} | {_ratio(st.get('process_s'), cli['wall_s'])}"
            f" | {_ratio(st.get('process_cpu_s'), cli['cpu_s'])}"
            f" | {_ratio(st.get('process_cpu_s'), floor['pass_cpu_s'])} |"
        )
    if ok:
        gw = _gm([r["storm"]["process_s"] / r["cli"]["wall_s"] for r in ok])
        gc = _gm([r["storm"]["process_cpu_s"] / r["cli"]["cpu_s"] for r in ok])
        gceil = _gm([r["storm"]["process_cpu_s"] / floor["pass_cpu_s"] for r in ok])
        slower = [r["name"] for r in ok if r["storm"]["process_cpu_s"] < r["cli"]["cpu_s"]]
        lines += [
            "",
            f"Geometric means over {len(ok)} models (above 1: tlswarm faster): Storm's process"
            f" over `tlswarm csl` {gw:.3g}x wall, {gc:.3g}x CPU. Slower than Storm (CPU) on:"
            f" {', '.join(slower) or 'none'}. Python's own start-up here: `python -c pass`"
            f" {floor['pass_wall_s']:.3f} s wall, {floor['pass_cpu_s']:.3f} s CPU;"
            f" `import numpy` {floor['numpy_wall_s']:.3f} s wall, {floor['numpy_cpu_s']:.3f} s"
            f" CPU. A Python process that did no work at all would reach {gceil:.3g}x CPU on"
            " the geometric mean (the ceiling column).",
        ]
    small = floor.get("small", [])
    if small:
        lines += [
            "",
            "Small models (issues 17 and 19: `tlswarm csl` within 0.3 s, whole process, best"
            " of 5 after a warm-up, human output):",
            "",
            "| model | states | query | path | wall s | cpu s |",
            "|---|---|---|---|---|---|",
        ]
        for r in small:
            lines.append(
                f"| {r['model']} | {r['states']} | `{r['formula']}` |"
                f" {'lite' if r['lite'] else 'numpy'} | {fmt(r['wall_s'])} | {fmt(r['cpu_s'])} |"
            )
    lines += [
        "",
        "## Synthesis against a plain scipy solve, at the same or tighter error",
        "",
        "In process, model loaded, best of the repeats (CPU s). Ours at eps = 1e-6 (the proven"
        " bound is what eps guarantees; the actual error is against the ODE ref). scipy"
        " DOP853 at rtol 1e-7 / atol 1e-9, and matched: the loosest of rtol 1e-3 ... 1e-11"
        " (atol = rtol / 100) whose error is at most ours (marked * where none is). Storm's"
        " check alone for reference.",
        "",
        "| model | query | value (ours) | proven bound | err ours | ours synth cpu s"
        " | scipy 1e-7 cpu s (err) | scipy matched rtol | scipy matched cpu s (err)"
        " | scipy matched / ours (cpu) | Storm value | Storm check cpu s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        st, mt = r["storm"], r["ode_matched"]
        storm_val = fmt(st.get("value"), 10) if "value" in st else st.get("error", "-")
        warn = f" ({st['warnings']} unreliable)" if st.get("warnings") else ""
        star = "" if mt["as_tight"] else "*"
        lines.append(
            f"| {r['name']} | `{r['formula']}` | {r['value']:.10g} | {fmt(r['error_bound'], 2)}"
            f" | {fmt(r['err_ours'], 2)} | {fmt(r['synth_cpu_s'])}"
            f" | {fmt(r['ode']['cpu_s'])} ({fmt(r['err_ode'], 2)}) | {mt['rtol']:g}{star}"
            f" | {fmt(mt['cpu_s'])} ({fmt(mt['err'], 2)}) | {_ratio(mt['cpu_s'], r['synth_cpu_s'])}"
            f" | {storm_val}{warn} | {fmt(st.get('check_cpu_s'))} |"
        )
    if rows:
        gm_m = _gm([r["ode_matched"]["cpu_s"] / r["synth_cpu_s"] for r in rows])
        gm_7 = _gm([r["ode"]["cpu_s"] / r["synth_cpu_s"] for r in rows])
        slow = [r["name"] for r in rows if r["ode_matched"]["cpu_s"] < r["synth_cpu_s"]]
        lines += [
            "",
            f"Geometric means (above 1: tlswarm faster): scipy matched over ours {gm_m:.3g}x,"
            f" scipy at 1e-7 over ours {gm_7:.3g}x. Slower than matched scipy on:"
            f" {', '.join(slow) or 'none'}.",
        ]
    OUT_MD.write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--only", nargs="*", help="model names (default: every model present)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--storm-timeout", type=float, default=120.0)
    ap.add_argument(
        "--table-only", action="store_true", help="rewrite the table from the last run's JSON"
    )
    ap.add_argument(
        "--merge",
        action="store_true",
        help="with --only: rerun those models (noisy rows) and keep the last run's other rows",
    )
    args = ap.parse_args(argv)
    if args.table_only:
        last = json.loads(OUT_JSON.read_text())
        LOAD.extend(last.get("load", ["?", "?"]))
        write(last["rows"], last["argv"], last["floor"])
        return 0
    index = json.loads((MODELS / "index.json").read_text())
    LOAD.append(_load())
    floor = python_floor(args.repeats)
    floor["small"] = small_runs(args.repeats)
    rows = []
    for entry in index:
        if args.only and entry["name"] not in args.only:
            continue
        if not (MODELS / f"{entry['name']}.json").exists():
            print(f"{entry['name']}: not converted (benchmarks/ctmdp_models.py)", file=sys.stderr)
            continue
        row = bench(entry, args.repeats, args.storm_timeout)
        print(
            f"{row['name']}: ours {row['value']:.8g} (ODE ref {row['ode_ref']['value']:.8g}) "
            f"synth {row['synth_s']:.3g}s cli {row['cli']['wall_s']:.3g}s storm "
            f"{row['storm'].get('value', row['storm'].get('error'))} "
            f"{row['storm'].get('check_s', '-')}",
            flush=True,
        )
        rows.append(row)
    LOAD.append(_load())
    if args.merge and OUT_JSON.exists():
        last = json.loads(OUT_JSON.read_text())
        fresh = {r["name"]: r for r in rows}
        rows = [fresh.pop(r["name"], r) for r in last["rows"]] + list(fresh.values())
        rerun = sorted(n for n in (args.only or []))
        argv = [*last["argv"], f"(rows {', '.join(rerun)} rerun with: {' '.join(argv)})"]
        LOAD[:] = [*last.get("load", ["?", "?"]), *LOAD]
        LOAD[:] = [LOAD[0], f"{LOAD[1]}; for the rerun {LOAD[2]} and {LOAD[3]}"]
        floor = last["floor"]  # the start-up floor and small models of the full run
    write(rows, argv, floor)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
