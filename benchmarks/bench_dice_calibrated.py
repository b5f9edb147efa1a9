"""Calibrated DICE (issue 17 part 4): pymunk-estimated rates, Specs 3.1-3.4 computed vs world."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from scipy.special import betaincinv

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.dice_layout import scenario_toml
from tlswarm.agents.minds import dice as dice_robot
from tlswarm.agents.scenario import parse_scenario
from tlswarm.coordinator import harness
from tlswarm.sim import calibrate as cal

OUT = Path("benchmarks/out/bench_dice_calibrated.json")
MODEL_OUT = Path("benchmarks/out/bench_dice_calibrated_model.json")
TABLE = Path("benchmarks/results/bench_dice_calibrated.md")
NAMES = ("3.1", "3.2", "3.3", "3.4")

# The world's actuators (docs/dice.md "Calibration"): a move takes 20/9 s, a slip begins on
# 12 % of the periods and goes on w.p. 7/8 per period, each move's speed varies by 30 %. The
# crossing times are then random (an intersection 3 moves plus slips) with a coefficient of
# variation near an exponential's 1 (0.8-1.1 by region class), and means near the hand-set
# model's (about 4 and 2 per minute against 3 and 1.5).
CONTROL_PERIOD = "2.2222222222222223"
MOTION = "\n[motion]\nslip = 0.12\nslip_ticks = 8\nspeed_noise = 0.3\n"
# Long-run specs: the time fraction over [BURN_IN, BURN_IN + HORIZON] minutes of each run.
BURN_IN = 10.0
HORIZON = 10.0


def scenario_text(formula: str, max_ticks: int) -> str:
    """The DICE scenario (reduced model's doors) with the variable actuators."""
    text = scenario_toml(doors=dice.REDUCED_DOORS, formula=formula, seed=0, max_ticks=max_ticks)
    text = text.replace("control_period = 6.666666666666667", f"control_period = {CONTROL_PERIOD}")
    return text + MOTION


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval for k successes in n runs (Beta quantiles)."""
    a = 1.0 - level
    lo = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a / 2))
    hi = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1 - a / 2))
    return lo, hi


def world_runs(formula: str, model, plan, runs: int, seed: int) -> np.ndarray:
    """``runs`` seeded runs of the pymunk world (coordinator/harness.py) with the DICE robot
    executing ``plan``: 1/0 per run for until specs (the until phases completed, Spec 3.4's
    outer one), the window's time fraction in the target for long-run specs."""
    per = float(CONTROL_PERIOD) / 60.0
    if plan.target is not None:
        window = (round(BURN_IN / per), round((BURN_IN + HORIZON) / per))
        ticks = window[1]
    else:
        window = None
        ticks = math.ceil(plan.bound / per) + 2
    scenario = parse_scenario(scenario_text(formula, ticks), "dice_calibrated.toml")
    mind = cal.calibrated_mind(scenario, model, plan)
    last = next((k for k, p in enumerate(plan.phases) if not p.until), len(plan.phases))
    out = np.zeros(runs)
    for i in range(runs):
        trace = harness.run(scenario.with_overrides(seed=seed + i), minds={0: mind})
        if window is not None:
            obs = trace.obs[window[0] : window[1]]
            states = [dice_robot.ctmdp_state(mind, o[0].cell, o[0].doors) for o in obs]
            out[i] = float(np.mean(plan.target[states]))
        else:
            state = trace.states[0]
            out[i] = trace.outcomes[0] == "satisfied" or state.phase >= last
    return out


def rate_rows(c: cal.Calibration) -> list[str]:
    hand = {"intersection": 3.0, "corridor": 1.5, "room": 1.5}
    lines = [
        "| rate (per minute) | events | exposure (min) | estimate | 95 % interval | hand-set |",
        "| --- | --- | --- | --- | --- | --- |",
    ]

    def line(name: str, e: cal.RateEstimate, ref: float) -> str:
        return (
            f"| {name} | {e.events} | {e.exposure:.1f} | {e.rate:.4f} | "
            f"[{e.lo:.4f}, {e.hi:.4f}] | {ref:g} |"
        )

    for k in cal.KINDS:
        lines.append(line(f"success, {k}", c.success[k], hand[k]))
    for k in cal.KINDS:
        if c.slip[k].exposure > 0:
            ref = dice.FAILURE_FRACTION * hand[k]
            lines.append(line(f"slip to another neighbour, {k}", c.slip[k], ref))
    for name, (o, cl) in c.doors.items():
        _, to_open, to_close = dice.DOORS[name]
        lines.append(line(f"door {name} opens", o, to_open))
        lines.append(line(f"door {name} closes", cl, to_close))
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=600, help="pymunk runs per U<=t spec")
    parser.add_argument("--fraction-runs", type=int, default=100, help="runs per S spec")
    parser.add_argument("--primitives", type=int, default=3000)
    parser.add_argument("--door-minutes", type=float, default=2000.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    t_all = time.perf_counter()
    specs = dice.load_specs("examples/dice/specs.csl")
    base = parse_scenario(scenario_text(specs[0], 40), "dice_calibrated.toml")
    t0 = time.perf_counter()
    c = cal.calibrate(
        base, primitives=args.primitives, door_minutes=args.door_minutes, seed=args.seed
    )
    t_cal = time.perf_counter() - t0
    model = cal.calibrated_dice(c, dice.REDUCED_DOORS)
    MODEL_OUT.parent.mkdir(parents=True, exist_ok=True)
    MODEL_OUT.write_text(json.dumps(model.to_json(), separators=(",", ":")) + "\n", "utf-8")
    rows = []
    for i, (name, formula) in enumerate(zip(NAMES, specs, strict=True)):
        t1 = time.perf_counter()
        plan = cal.plan_for(model, formula)
        solve = time.perf_counter() - t1
        value = float(plan.values[model.initial])
        _, hand_plan = dice_robot.synthesise(dice.REDUCED_DOORS, formula, 1e-4)
        hand_value = float(hand_plan.values[model.initial])
        long_run = plan.target is not None
        n = args.fraction_runs if long_run else args.runs
        t2 = time.perf_counter()
        samples = world_runs(formula, model, plan, n, 10_000 * (i + 1) + args.seed)
        t_world = time.perf_counter() - t2
        mean = float(samples.mean())
        if long_run:
            half = 1.96 * float(samples.std(ddof=1)) / math.sqrt(n)
            lo, hi = mean - half, mean + half
            kind = "time fraction, normal 95 %"
        else:
            lo, hi = clopper_pearson(int(samples.sum()), n)
            kind = "success, Clopper-Pearson 95 %"
        rows.append(
            {
                "spec": name,
                "formula": formula,
                "computed": value,
                "hand_set_computed": hand_value,
                "world": mean,
                "world_lo": lo,
                "world_hi": hi,
                "interval": kind,
                "runs": n,
                "difference": mean - value,
                "within_0_05": abs(mean - value) <= 0.05,
                "value_in_interval": lo - 1e-9 <= value <= hi + 1e-9,
                "solve_s": solve,
                "world_s": t_world,
            }
        )
        print(rows[-1], flush=True)
    total = time.perf_counter() - t_all
    OUT.write_text(
        json.dumps({"calibration": c.to_json(), "rows": rows, "seconds": total}, indent=1) + "\n",
        encoding="utf-8",
    )
    lines = [
        "# Calibrated DICE: Specifications 3.1-3.4 computed and in the pymunk world",
        "",
        f"`.venv/bin/python -m benchmarks.bench_dice_calibrated --runs {args.runs} "
        f"--fraction-runs {args.fraction_runs} --primitives {args.primitives} --door-minutes "
        f"{args.door_minutes:g} --seed {args.seed}` on the shared 2-core box: {total:.0f} s "
        f"in all ({t_cal:.0f} s calibrating).",
        "",
        "The world: the DICE scenario (reduced model's doors d1, d5, d7, d8) with variable "
        f"actuators, control period {float(CONTROL_PERIOD):.4f} s and "
        f"`{', '.join(MOTION.split(chr(10))[2:-1])}` in `[motion]` "
        '(docs/dice.md "Calibration"). `sim/calibrate.py` runs '
        f"{args.primitives} motion primitives (a random walk of go_X driven as the DICE robot "
        f"drives them, no doors) and watches the doors for {args.door_minutes:g} minutes "
        "(4 seeds), and estimates every rate of the CTMDP by maximum likelihood "
        "(events / exposure) with its exact 95 % Gamma interval:",
        "",
        *rate_rows(c),
        "",
        "The world's motion never drifts into another region (its slips only delay), so the "
        "calibrated model has no drift transitions; its upper bounds are above. Hence "
        "Spec 3.2 is 1 in both: its policy shuttles between S regions and nothing ever "
        "takes the robot out (the hand-set model's drift did).",
        "",
        "Validation (the seed's Table 3.1 analogue): each spec's policy synthesised on the "
        "calibrated CTMDP (epsilon 1e-4), its computed value at the start state, and the same "
        "policy executed by the DICE robot (agents/minds/dice.py) in the pymunk world, "
        "seeded in-process runs of `coordinator/harness.py`. Until specs: success rate with "
        "the exact binomial interval (Spec 3.4: its until phase, the inner one is long-run); "
        f"long-run specs: the time fraction in the target over [{BURN_IN:g}, "
        f"{BURN_IN + HORIZON:g}] min per run, normal interval. `hand-set` is the value the "
        "hand-set model (dice.build_dice) computes for the same spec.",
        "",
        "| spec | computed (calibrated) | pymunk world | 95 % interval | runs | world - computed "
        "| within 0.05 | computed in interval | hand-set computed | solve (s) | pymunk (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        lines.append(
            f"| {r['spec']} | {r['computed']:.4f} | {r['world']:.4f} | "
            f"[{r['world_lo']:.4f}, {r['world_hi']:.4f}] | {r['runs']} | "
            f"{r['difference']:+.4f} | {'yes' if r['within_0_05'] else 'no'} | "
            f"{'yes' if r['value_in_interval'] else 'no'} | {r['hand_set_computed']:.4f} | "
            f"{r['solve_s']:.2f} | {r['world_s']:.1f} |"
        )
    TABLE.parent.mkdir(parents=True, exist_ok=True)
    TABLE.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
