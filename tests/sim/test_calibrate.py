"""DICE calibration: the rate estimator and its intervals, and a real pymunk calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tlswarm.agents.ctmdp import dice
from tlswarm.agents.ctmdp.dice_layout import scenario_toml
from tlswarm.agents.scenario import parse_scenario
from tlswarm.sim import calibrate as cal


def test_interval_closed_forms():
    # k = 0: lower 0, upper the Exp(1) quantile 0.975 = ln 40 (over T)
    e = cal.estimate_rate(0, 2.0)
    assert (e.rate, e.lo) == (0.0, 0.0)
    assert e.hi == pytest.approx(math.log(40.0) / 2.0, rel=1e-12)
    # k = 1: lower is the Exp(1) quantile 0.025 = -ln 0.975
    e = cal.estimate_rate(1, 1.0)
    assert e.lo == pytest.approx(-math.log(0.975), rel=1e-12)
    # Gamma(k+1) upper quantile: P(Poisson(hi T) <= k) = 0.025, checked by the Poisson sum
    e = cal.estimate_rate(7, 3.0)
    mu = e.hi * 3.0
    cdf = sum(math.exp(-mu) * mu**j / math.factorial(j) for j in range(8))
    assert cdf == pytest.approx(0.025, abs=1e-10)
    mu = e.lo * 3.0
    tail = 1 - sum(math.exp(-mu) * mu**j / math.factorial(j) for j in range(7))
    assert tail == pytest.approx(0.025, abs=1e-10)
    assert e.rate == 7 / 3.0


@pytest.mark.parametrize(("events", "exposure"), [(-1, 1.0), (1.5, 1.0), (True, 1.0), (1, 0.0)])
def test_bad_counts_are_refused(events, exposure):
    with pytest.raises(cal.CalibrationError):
        cal.estimate_rate(events, exposure)


@pytest.mark.parametrize(("rate", "n"), [(2.0, 5), (0.4, 40)])
def test_interval_covers_exponential_samples(rate, n):
    """n exponential sojourns per replicate: the 95 % interval covers the true rate in
    >= 95 % of 2000 replicates (the interval is conservative), and the MLE's mean is the
    rate within its spread."""
    rng = np.random.default_rng(17)
    reps = 2000
    covered = 0
    estimates = []
    for _ in range(reps):
        t = float(rng.exponential(1.0 / rate, n).sum())
        e = cal.estimate_rate(n, t)
        covered += e.lo <= rate <= e.hi
        estimates.append(e.rate)
    share = covered / reps
    # binomial sd at 0.95 over 2000 replicates is 0.005
    assert 0.94 <= share <= 0.99
    # E[n / Gamma(n, rate)] = rate n / (n - 1): the MLE's known bias
    assert np.mean(estimates) == pytest.approx(rate * n / (n - 1), rel=0.05)


def test_censored_race_recovers_both_rates():
    """Primitives as exponential races (success rate a, slip rate b to each of m others),
    some cut off at a horizon (censored: exposure without event): both rates recovered."""
    rng = np.random.default_rng(3)
    a, b, m, horizon = 3.0, 0.25, 2, 0.4
    prims = []
    for _ in range(4000):
        t_hit = rng.exponential(1 / a)
        t_slip = rng.exponential(1 / (b * m))
        t = min(t_hit, t_slip, horizon)
        entered = "X" if t == t_hit else ("Y" if t == t_slip else "R")
        prims.append(
            cal.Primitive(
                region="R",
                kind="intersection",
                target="X",
                entered=entered,
                minutes=float(t),
                others=m,
            )
        )
    for kind in ("corridor", "room"):  # the estimator wants every class
        prims.append(
            cal.Primitive(region="C", kind=kind, target="X", entered="X", minutes=1.0, others=0)
        )
    c = cal.estimate(prims, [])
    s, d = c.success["intersection"], c.slip["intersection"]
    assert s.lo <= a <= s.hi and d.lo <= b <= d.hi
    assert c.slip["room"].rate == 0.0


def hand_set_calibration() -> cal.Calibration:
    """The hand-set model's rates as a calibration (exact counts over unit exposure)."""

    def r(x: float) -> cal.RateEstimate:
        return cal.RateEstimate(events=1, exposure=1.0, rate=x, lo=x, hi=x)

    mu = {"intersection": 3.0, "corridor": 1.5, "room": 1.5}
    return cal.Calibration(
        success={k: r(v) for k, v in mu.items()},
        slip={k: r(dice.FAILURE_FRACTION * v) for k, v in mu.items()},
        doors={n: (r(o), r(c)) for n, (_, o, c) in dice.DOORS.items()},
        primitives=0,
        door_minutes=0.0,
    )


def test_calibrated_model_with_the_hand_set_rates_is_build_dice():
    doors = dice.REDUCED_DOORS
    mine = cal.calibrated_dice(hand_set_calibration(), doors)
    theirs = dice.build_dice(doors)
    assert mine.n_states == theirs.n_states and mine.initial == theirs.initial
    assert [mine.pair_name(k) for k in range(mine.n_pairs)] == [
        theirs.pair_name(k) for k in range(theirs.n_pairs)
    ]
    assert abs(mine.rates - theirs.rates).max() < 1e-12
    for name in dice.LABELS:
        assert np.array_equal(mine.label(name), theirs.label(name))


def dice_scenario(motion: str = "") -> object:
    text = scenario_toml(
        doors=dice.REDUCED_DOORS,
        formula=dice.load_specs("examples/dice/specs.csl")[0],
        seed=0,
        max_ticks=40,
    )
    return parse_scenario(text + motion, "dice.toml")


def test_real_calibration_without_variability_gives_the_crossing_times():
    """Fixed crossing times in the world (3, 6 and 5 moves of 20/3 s): the MLE is exactly
    their inverse, no slip ever happens, and the doors' exact chains are recovered."""
    scenario = dice_scenario()
    prims = cal.run_primitives(scenario, primitives=300, seed=1)
    # an intersection is 3 control periods of 1/9 min each, always
    assert all(round(p.minutes * 9, 9) == 3 for p in prims if p.kind == "intersection")
    counts = cal.run_doors(scenario, minutes=300.0, seeds=[1, 2])
    c = cal.estimate(prims, counts, door_minutes=600.0)
    assert c.success["intersection"].rate == pytest.approx(3.0)
    assert c.success["corridor"].rate == pytest.approx(1.5)
    assert c.success["room"].rate == pytest.approx(1.8)
    assert all(c.slip[k].events == 0 for k in cal.KINDS)
    assert set(c.doors) == set(dice.REDUCED_DOORS)
    for name, (o, cl) in c.doors.items():
        _, to_open, to_close = dice.DOORS[name]
        assert o.events > 30 and cl.events > 30
        # 99.9 % intervals: 8 rates, a miss of the true value has probability < 1 %
        lo_o = cal.estimate_rate(o.events, o.exposure, level=0.999)
        lo_c = cal.estimate_rate(cl.events, cl.exposure, level=0.999)
        assert lo_o.lo <= to_open <= lo_o.hi, name
        assert lo_c.lo <= to_close <= lo_c.hi, name


def test_variability_slows_the_primitives_and_is_seeded():
    scenario = dice_scenario("\n[motion]\nslip = 0.1\nslip_ticks = 10\nspeed_noise = 0.3\n")
    a = cal.run_primitives(scenario, primitives=200, seed=4)
    assert a == cal.run_primitives(scenario, primitives=200, seed=4)
    c = cal.estimate(a, [])
    assert c.success["intersection"].hi < 3.0 and c.success["corridor"].hi < 1.5
    times = np.array([p.minutes for p in a if p.kind == "corridor"])
    assert times.std() / times.mean() > 0.3  # no longer a fixed crossing time


def test_the_calibration_refuses_another_map():
    text = """\
[run]
name = "x"
[world]
map = \"\"\"
###
#.#
###
\"\"\"
[[robot]]
start = [1, 1]
task = "F a"
[labels]
"""
    with pytest.raises(cal.CalibrationError, match="DICE layout"):
        cal.run_primitives(
            parse_scenario(text.replace("[labels]\n", ""), "x.toml"), primitives=1, seed=0
        )
