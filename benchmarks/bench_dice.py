"""DICE Table 3.1: Specs 3.1-3.4 computed, Monte-Carlo on the CTMDP, and in the pymunk world."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from tlswarm.agents.ctmdp import dice, phases
from tlswarm.agents.ctmdp.dice_layout import NESTED_SPEC, scenario_toml
from tlswarm.agents.minds import dice as dice_robot
from tlswarm.agents.scenario import parse_scenario
from tlswarm.sim.world import World, make_noise

OUT = Path("benchmarks/out/bench_dice.json")
TABLE = Path("benchmarks/results/bench_dice.md")


# Long-run specs: the time fraction over [BURN_IN, BURN_IN + HORIZON] minutes, in both simulators.
BURN_IN = 20.0
HORIZON = 20.0


def pymunk_samples(doors: tuple[str, ...], text: str, runs: int, seed: int) -> np.ndarray:
    """``runs`` seeded runs of the pymunk world with these doors and the DICE robot's mind,
    stepped in this process (the same world and step the processes run, without the bus).

    Until specs: 1.0 where the robot completes every until phase (nested tasks: the outer
    goal, then each inner one with its clock reset; a long-run inner phase counts as reached
    on entering it). Long-run specs: the fraction of the window's control periods that start
    in a state of the target set.
    """
    scenario = parse_scenario(scenario_toml(doors=doors, formula=text, seed=0, max_ticks=1))
    mind = dice_robot.DiceMind.build(scenario, 0)
    plan = mind.plan
    window = None
    if plan.target is not None:
        per = mind.minutes_per_tick
        window = (round(BURN_IN / per), round((BURN_IN + HORIZON) / per))
    # the first long-run phase of a nested until task: reaching it completes the until phases
    last = next((k for k, p in enumerate(plan.phases) if not p.until), len(plan.phases))
    sensor = None
    out = np.zeros(runs)
    for i in range(runs):
        run_seed = seed + i
        world = World.from_scenario(scenario.with_overrides(seed=run_seed))
        # one sensor for every run: it only caches what each cell shows on this static map
        sensor = sensor or world.sensor
        world.sensor = sensor
        noise = make_noise(run_seed, [0])
        wstate, obs = world.reset(noise)
        state = dice_robot.DiceState()
        inside = 0
        tick = 0
        while True:
            o = obs[0]
            if window is not None:
                if tick >= window[1]:
                    break
                if tick >= window[0]:
                    inside += bool(plan.target[dice_robot.ctmdp_state(mind, o.cell, o.doors)])
            state, cmd, _, _ = dice_robot.step(mind, state, o, ())
            if cmd.done or (window is None and state.phase >= last):
                break
            wstate, obs = world.step(wstate, {0: cmd.action}, noise)
            tick += 1
        if window:
            out[i] = inside / (window[1] - window[0])
        else:
            out[i] = state.outcome == "satisfied" or state.phase >= last
    return out


def row(doors, name: str, text: str, runs: int, seed: int, pymunk_runs: int) -> dict:
    t0 = time.perf_counter()
    model, plan = dice_robot.synthesise(tuple(doors), text, 1e-4)
    solve = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    t1 = time.perf_counter()
    chain = None
    if plan.goal is not None:
        samples = dice.simulate_until(
            model, plan.policy, plan.safe, plan.goal, plan.bound, runs=runs, rng=rng
        )
        # the whole nested policy: every until phase, each with its clock reset on entry
        whole, _ = phases.simulate_phases(model, plan.phases, runs=runs, rng=rng)
        chain = float(plan.chains[0][model.initial])
        c_mean, c_lo, c_hi = dice.mean_interval(whole.astype(float))
    else:
        samples = dice.simulate_fraction(
            model, plan.policy, plan.target, burn_in=BURN_IN, horizon=HORIZON, runs=runs, rng=rng
        )
    sim = time.perf_counter() - t1
    mean, lo, hi = dice.mean_interval(samples.astype(float))
    t2 = time.perf_counter()
    world = pymunk_samples(tuple(doors), text, pymunk_runs, 1000 * seed)
    pym = time.perf_counter() - t2
    w_mean, w_lo, w_hi = dice.mean_interval(world)
    value = float(plan.values[model.initial])
    return {
        "spec": name,
        "model": f"{model.n_states} states",
        "formula": text,
        "value": value,
        "mc_mean": mean,
        "mc_lo": lo,
        "mc_hi": hi,
        "inside": bool(lo - 1e-4 <= value <= hi + 1e-4),
        "runs": runs,
        "world_mean": w_mean,
        "world_lo": w_lo,
        "world_hi": w_hi,
        "world_runs": pymunk_runs,
        "phases": len(plan.phases),
        "chain": chain,
        "chain_mc": None if chain is None else (c_mean, c_lo, c_hi),
        "chain_inside": None if chain is None else bool(c_lo - 1e-4 <= chain <= c_hi + 1e-4),
        "solve_s": solve,
        "sim_s": sim,
        "world_s": pym,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=2000)
    parser.add_argument(
        "--world-runs", type=int, default=1000, help="pymunk runs per U<=t spec (3.1, 3.4)"
    )
    parser.add_argument(
        "--world-fraction-runs", type=int, default=200, help="pymunk runs per S spec (3.2, 3.3)"
    )
    args = parser.parse_args(argv)
    specs = [*dice.load_specs("examples/dice/specs.csl"), NESTED_SPEC]
    names = ["3.1", "3.2", "3.3", "3.4", "N"]
    long_run = {"3.2", "3.3"}

    def world_runs(name: str) -> int:
        return args.world_fraction_runs if name in long_run else args.world_runs

    rows = [
        row(dice.REDUCED_DOORS, n, s, args.runs, i, world_runs(n))
        for i, (n, s) in enumerate(zip(names, specs, strict=True))
    ]
    # The full model (all 8 doors switching) for every spec: the long-run path iterates
    # with proven bounds where the LPs' factorisations fill in (docs/ctmdp.md).
    rows += [
        row(dice.DOOR_NAMES, n, s, args.runs, 10 + i, world_runs(n))
        for i, (n, s) in enumerate(zip(names, specs, strict=True))
    ]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
    lines = [
        "# DICE: Specifications 3.1-3.4 (like the seed's Table 3.1)",
        "",
        f"`.venv/bin/python -m benchmarks.bench_dice --runs {args.runs} --world-runs "
        f"{args.world_runs} --world-fraction-runs {args.world_fraction_runs}` "
        "on the shared 2-core box, epsilon 1e-4.",
        f"Monte-Carlo: {args.runs} seeded runs of the CTMDP under the synthesised policy; 95% "
        "normal interval. Long-run specs (3.2, 3.3): time fraction over [20, 40] min per run. "
        f"Reduced model: doors {', '.join(dice.REDUCED_DOORS)} switch, the others stay open "
        "(27 x 16 states); full model: all 8 doors (27 x 256 states).",
        "",
        "Pymunk world: seeded runs of sim/world.py with the doors of the model (exact "
        "exponential door chains, one-way door walls) and the DICE robot's mind "
        "(agents/minds/dice.py) executing the same policy, stepped in this process; "
        "examples/dice/dice.toml's time scaling (docs/dice.md). Its traversal times are "
        "fixed numbers of moves, not exponential, and its motion never drifts, so its rate "
        "is not expected to equal the CTMDP's value (as the seed's real-robot column).",
        "",
        "Whole task (until specs): the probability of completing every until phase of the"
        " nested policy - the outer goal, then the inner operator's policy with its clock"
        " reset on entering the goal (`phases.chain_value`, exact policy evaluation) - and"
        " the Monte-Carlo of the whole nested policy (`phases.simulate_phases`, same runs);"
        " the pymunk column counts the same whole task. Spec N: "
        f"`{NESTED_SPEC}`. For 3.4 the inner phase is long-run (it never ends): the whole"
        " task is its outer phase.",
        "",
        "| spec | model | phases | computed | Monte-Carlo mean | 95% interval | inside |"
        " whole task computed | whole task Monte-Carlo [95%] | inside | pymunk world |"
        " pymunk 95% interval | pymunk runs | solve (s) | simulate (s) | pymunk (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
        " --- | --- |",
    ]
    for r in rows:
        if r["chain"] is None:
            whole = "- | - | -"
        else:
            cm, clo, chi = r["chain_mc"]
            flag = "yes" if r["chain_inside"] else "no"
            whole = f"{r['chain']:.4f} | {cm:.4f} [{clo:.4f}, {chi:.4f}] | {flag}"
        lines.append(
            f"| {r['spec']} | {r['model']} | {r['phases']} | {r['value']:.4f} | "
            f"{r['mc_mean']:.4f} | [{r['mc_lo']:.4f}, {r['mc_hi']:.4f}] | "
            f"{'yes' if r['inside'] else 'no'} | {whole} | "
            f"{r['world_mean']:.4f} | [{r['world_lo']:.4f}, {r['world_hi']:.4f}] | "
            f"{r['world_runs']} | {r['solve_s']:.2f} | {r['sim_s']:.2f} | {r['world_s']:.2f} |"
        )
    TABLE.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
