"""DICE (seed §3.4): our corridor/intersection/door map, its CTMDP, and a Monte-Carlo simulator."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError, Floats, Ints, Mask
from tlswarm.agents.ctmdp.synthesis import Policy

# ---- the map ------------------------------------------------------------------------------
# Our own layout (the seed's Fig. 3.1 is an image, not in the text): intersections I1..I5 on a
# top row and I6..I10 below; C1..C8 join neighbours along the rows, C9..C13 join the rows, and
# C14..C17 are dead-end corridors (rooms) off I3, I8, I1 and I10.
INTERSECTIONS: tuple[str, ...] = tuple(f"I{i}" for i in range(1, 11))
CORRIDORS: Mapping[str, tuple[str, ...]] = {
    "C1": ("I1", "I2"),
    "C2": ("I2", "I3"),
    "C3": ("I3", "I4"),
    "C4": ("I4", "I5"),
    "C5": ("I6", "I7"),
    "C6": ("I7", "I8"),
    "C7": ("I8", "I9"),
    "C8": ("I9", "I10"),
    "C9": ("I1", "I6"),
    "C10": ("I2", "I7"),
    "C11": ("I3", "I8"),
    "C12": ("I4", "I9"),
    "C13": ("I5", "I10"),
    "C14": ("I3",),
    "C15": ("I8",),
    "C16": ("I1",),
    "C17": ("I10",),
}
REGIONS: tuple[str, ...] = tuple(CORRIDORS) + INTERSECTIONS

# Door d_k sits in a corridor: while closed, the robot cannot enter that corridor (it can
# always leave it). Rates per minute: (closed -> open, open -> closed).
DOORS: Mapping[str, tuple[str, float, float]] = {
    "d1": ("C2", 0.6, 0.3),
    "d2": ("C4", 0.5, 0.5),
    "d3": ("C6", 0.8, 0.2),
    "d4": ("C8", 0.4, 0.4),
    "d5": ("C10", 0.3, 0.6),
    "d6": ("C12", 0.7, 0.3),
    "d7": ("C14", 0.5, 0.25),
    "d8": ("C15", 0.6, 0.4),
}

# S safe, R relatively safe, U unsafe (exactly one of the three per region), E fire
# extinguisher, DA / DB destinations A and B.
REGION_LABELS: Mapping[str, tuple[str, ...]] = {
    "C1": ("S",),
    "C2": ("S",),
    "C3": ("U",),
    "C4": ("R", "E"),
    "C5": ("S",),
    "C6": ("R",),
    "C7": ("U",),
    "C8": ("S",),
    "C9": ("R",),
    "C10": ("R", "E"),
    "C11": ("U",),
    "C12": ("S",),
    "C13": ("R",),
    "C14": ("S", "DA"),
    "C15": ("R", "DB"),
    "C16": ("R", "E"),
    "C17": ("S", "E"),
    "I1": ("S",),
    "I2": ("S",),
    "I3": ("R",),
    "I4": ("S",),
    "I5": ("U",),
    "I6": ("S",),
    "I7": ("R", "E"),
    "I8": ("R",),
    "I9": ("S",),
    "I10": ("S",),
}
LABELS: tuple[str, ...] = ("S", "R", "U", "E", "DA", "DB")

# Motion primitives: "go_X" drives to the adjacent region X. It succeeds at the success rate
# of the region it leaves (corridors are longer than intersections) and drifts to each other
# open neighbour at FAILURE_FRACTION of that rate (noisy actuators, seed §3.2).
SUCCESS_RATE = {"corridor": 1.5, "intersection": 3.0}
FAILURE_FRACTION = 0.1
START_REGION = "I6"


def neighbours(region: str) -> tuple[str, ...]:
    """Regions adjacent to ``region``: a corridor's ends, an intersection's corridors."""
    if region in CORRIDORS:
        return CORRIDORS[region]
    return tuple(c for c, ends in CORRIDORS.items() if region in ends)


@dataclass(frozen=True, kw_only=True)
class DiceState:
    """A CTMDP state: the robot's region and the open/closed state of each door."""

    region: str
    open_doors: frozenset[str]


DOOR_NAMES = tuple(DOORS)
# The reduction used where the long-run LPs on all 2^8 configurations are too slow (docs/dice.md):
# the doors of the two destinations and two more switch, the other four stay open.
REDUCED_DOORS: tuple[str, ...] = ("d1", "d5", "d7", "d8")


def state_index(region: str, door_bits: int, n_doors: int = len(DOORS)) -> int:
    """Index of (region, doors); bit i of ``door_bits`` set when the i-th modelled door is open."""
    return REGIONS.index(region) * (1 << n_doors) + door_bits


def decode(state: int, doors: tuple[str, ...] = DOOR_NAMES) -> DiceState:
    r, bits = divmod(int(state), 1 << len(doors))
    return DiceState(
        region=REGIONS[r],
        open_doors=frozenset(d for i, d in enumerate(doors) if bits >> i & 1),
    )


class NoWayOut(CTMDPError):
    """A region of the DICE map that nothing ever leaves (its rates are all zero)."""


def region_kind(region: str) -> str:
    """A region's motion class: intersection, corridor (two ends) or room (a dead end)."""
    if region in INTERSECTIONS:
        return "intersection"
    return "room" if len(CORRIDORS[region]) == 1 else "corridor"


KINDS: tuple[str, ...] = ("intersection", "corridor", "room")


@dataclass(frozen=True, kw_only=True)
class DiceRates:
    """The DICE CTMDP's rates (per minute): by region class (``region_kind``) a move's success
    rate and its slip rate to each other open neighbour, and per door its (opening, closing)
    rates. A zero rate leaves its transitions out. ``hand_set()``: the map's own rates
    (SUCCESS_RATE, FAILURE_FRACTION, DOORS); ``sim/calibrate.py`` gives measured ones."""

    success: Mapping[str, float]
    slip: Mapping[str, float]
    doors: Mapping[str, tuple[float, float]]

    def __post_init__(self) -> None:
        for what, table in (("success", self.success), ("slip", self.slip)):
            for kind in KINDS:
                _check_rate(table.get(kind), f"{what} rate of a {kind}")
        for door, pair in self.doors.items():
            if not (isinstance(pair, tuple) and len(pair) == 2):
                raise CTMDPError(f"door {door!r}: expected (opening, closing) rates, got {pair!r}")
            for name, rate in zip(("opening", "closing"), pair, strict=True):
                _check_rate(rate, f"{name} rate of door {door!r}")

    @classmethod
    def hand_set(cls) -> DiceRates:
        """The rates the map was written with (rooms are corridors, slips a fraction)."""
        success = {
            k: SUCCESS_RATE["intersection" if k == "intersection" else "corridor"] for k in KINDS
        }
        return cls(
            success=success,
            slip={k: FAILURE_FRACTION * mu for k, mu in success.items()},
            doors={d: (to_open, to_close) for d, (_, to_open, to_close) in DOORS.items()},
        )


def _check_rate(rate: object, what: str) -> None:
    if isinstance(rate, bool) or not isinstance(rate, int | float):
        raise CTMDPError(f"the {what} must be a number, got {rate!r}")
    if not (math.isfinite(rate) and rate >= 0):
        raise CTMDPError(f"the {what} must be finite and non-negative, got {rate!r}")


def build_dice(doors: tuple[str, ...] = DOOR_NAMES, *, rates: DiceRates | None = None) -> CTMDP:
    """The DICE CTMDP: 27 regions x 2^len(doors) door configurations, start I6, doors open.

    ``doors`` picks the doors that switch; the others stay open (a documented reduction for
    runs that need a smaller model; the default models all 8). ``rates``: the success, slip
    and door rates (default ``DiceRates.hand_set()``; each modelled door needs its rates).
    """
    unknown = [d for d in doors if d not in DOORS]
    if unknown or len(set(doors)) != len(doors):
        raise CTMDPError(f"doors {doors!r}: expected distinct names among {', '.join(DOORS)}")
    rates = DiceRates.hand_set() if rates is None else rates
    missing = [d for d in doors if d not in rates.doors]
    if missing:
        raise CTMDPError(f"doors {missing}: no opening and closing rates given")
    n_doors = len(doors)
    n_conf = 1 << n_doors
    door_at = {DOORS[d][0]: i for i, d in enumerate(doors)}

    def is_open(region: str, bits: int) -> bool:
        i = door_at.get(region)
        return i is None or bool(bits >> i & 1)

    transitions: list[tuple[int, str, int, float]] = []
    for region in REGIONS:
        kind = region_kind(region)
        mu, drift = rates.success[kind], rates.slip[kind]
        for bits in range(n_conf):
            s = state_index(region, bits, n_doors)
            # door switching happens whatever the robot does; it keeps the robot in place
            flips = []
            for i, d in enumerate(doors):
                to_open, to_close = rates.doors[d]
                rate = to_close if bits >> i & 1 else to_open
                if rate > 0:
                    flips.append((s ^ (1 << i), rate))
            reachable = [x for x in neighbours(region) if is_open(x, bits)]
            moves: list[tuple[str, str | None]] = [(f"go_{x}", x) for x in reachable]
            if not moves:  # every way out is shut: the robot waits for a door
                moves = [("wait", None)]
            for action, target in moves:
                for dst, rate in flips:
                    transitions.append((s, action, dst, rate))
                if target is None:
                    continue
                if mu > 0:
                    transitions.append((s, action, state_index(target, bits, n_doors), mu))
                if drift > 0:
                    for other in reachable:
                        if other != target:
                            dst = state_index(other, bits, n_doors)
                            transitions.append((s, action, dst, drift))
                if not flips and mu <= 0:
                    raise NoWayOut(
                        f"region {region}: no way out (success rate 0 and no door switching)"
                    )
    labels: dict[str, list[int]] = {name: [] for name in LABELS}
    for region in REGIONS:
        for name in REGION_LABELS[region]:
            labels[name].extend(state_index(region, b, n_doors) for b in range(n_conf))
    return CTMDP.from_transitions(
        n_states=len(REGIONS) * n_conf,
        initial=state_index(START_REGION, n_conf - 1, n_doors),
        labels=labels,
        transitions=transitions,
    )


# ---- Monte-Carlo simulation ---------------------------------------------------------------


class _Sampler:
    """Vectorised jump sampling: one row of the rate matrix per (run, chosen pair)."""

    def __init__(self, model: CTMDP) -> None:
        r = model.rates.tocsr()
        self.exit = np.asarray(model.exit_rates, dtype=float)
        self.dst = r.indices
        rows = np.repeat(np.arange(r.shape[0]), np.diff(r.indptr))
        csum = np.concatenate([[0.0], np.cumsum(r.data)])
        cum = (csum[1:] - csum[r.indptr[:-1]][rows]) / self.exit[rows]
        cum[r.indptr[1:] - 1] = 1.0  # exact row ends so r + u (u < 1) stays in row r
        self.key = rows + cum
        self.pair_of: dict[tuple[int, str], int] = {
            (int(model.pair_state[k]), model.pair_name(k)): k for k in range(model.n_pairs)
        }
        self.first_pair = np.asarray(model.pair_ptr[:-1])

    def jump(self, pairs: Ints, rng: np.random.Generator) -> Ints:
        u = rng.random(pairs.size)
        dst: Ints = self.dst[np.searchsorted(self.key, pairs + u, side="right")]
        return dst


def policy_table(model: CTMDP, policy: Policy, sampler: _Sampler | None = None) -> Ints:
    """Pair index per (policy piece, state); states the policy leaves open use their first pair."""
    sampler = sampler or _Sampler(model)
    table = np.tile(sampler.first_pair, (len(policy.actions), 1))
    for k, row in enumerate(policy.actions):
        for s, name in enumerate(row):
            if name is not None:
                table[k, s] = sampler.pair_of[(s, name)]
    return table


def simulate_until(
    model: CTMDP,
    policy: Policy,
    safe: Mask,
    goal: Mask,
    bound: float,
    *,
    runs: int,
    rng: np.random.Generator,
    start: int | None = None,
) -> Mask:
    """Runs of ``safe U<=bound goal`` from ``start`` under the policy: a bool per run.

    Piecewise policies switch action at their breakpoints of remaining time even in the
    middle of a sojourn (late policies); by memorylessness the holding time is redrawn there.
    """
    first = model.initial if start is None else start
    success, _ = until_runs(model, policy, safe, goal, bound, starts=np.full(runs, first), rng=rng)
    return success


def until_runs(
    model: CTMDP,
    policy: Policy,
    safe: Mask,
    goal: Mask,
    bound: float,
    *,
    starts: Ints,
    rng: np.random.Generator,
) -> tuple[Mask, Ints]:
    """``simulate_until`` from one start state per run: (success, state where each run
    ended: the goal state it entered, the unsafe state, or where the bound passed)."""
    runs = int(starts.size)
    if not math.isfinite(bound):
        raise CTMDPError("simulate_until needs a finite time bound")
    sampler = _Sampler(model)
    table = policy_table(model, policy, sampler)
    # piece boundaries in elapsed time: piece k covers remaining time (b[k], b[k+1]]
    inner = np.asarray(policy.breakpoints[1:-1] if policy.kind == "piecewise" else (), float)
    lows = np.concatenate([[0.0], inner])  # piece k covers remaining time (lows[k], ...]
    state = np.array(starts, dtype=np.int64, copy=True)
    clock = np.zeros(runs)
    # the piece is tracked, not recomputed from the clock, so rounding cannot repeat a switch
    piece_of = np.full(runs, min(int(np.searchsorted(inner, bound, side="left")), len(table) - 1))
    done = goal[state] | ~safe[state]
    success: Mask = goal[state].copy()
    live = np.flatnonzero(~done)
    while live.size:
        s, t = state[live], clock[live]
        piece = piece_of[live]
        pairs = table[piece, s]
        lower = lows[piece]  # the piece ends when the remaining time drops to this
        hold = rng.exponential(1.0 / sampler.exit[pairs])
        switch = t + hold > bound - lower
        jumped = ~switch
        nxt = s.copy()
        if jumped.any():
            nxt[jumped] = sampler.jump(pairs[jumped], rng)
        clock[live] = np.where(switch, bound - lower, t + hold)
        state[live] = nxt
        piece_of[live] = np.where(switch, piece - 1, piece)
        timeout = switch & (piece == 0)
        hit = jumped & goal[nxt]
        fail = jumped & ~goal[nxt] & ~safe[nxt]
        success[live[hit]] = True
        done[live[hit | fail | timeout]] = True
        live = live[~(hit | fail | timeout)]
    return success, state


def simulate_fraction(
    model: CTMDP,
    policy: Policy,
    target: Mask,
    *,
    burn_in: float,
    horizon: float,
    runs: int,
    rng: np.random.Generator,
) -> Floats:
    """Time fraction in ``target`` over [burn_in, burn_in + horizon], stationary policy."""
    sampler = _Sampler(model)
    pairs_of = policy_table(model, policy, sampler)[0]
    state = np.full(runs, model.initial)
    clock = np.zeros(runs)
    inside = np.zeros(runs)
    end = burn_in + horizon
    live = np.arange(runs)
    while live.size:
        s, t = state[live], clock[live]
        pairs = pairs_of[s]
        t2 = t + rng.exponential(1.0 / sampler.exit[pairs])
        overlap = np.clip(np.minimum(t2, end) - np.maximum(t, burn_in), 0.0, None)
        inside[live] += overlap * target[s]
        clock[live] = t2
        state[live] = sampler.jump(pairs, rng)
        live = live[t2 < end]
    return inside / horizon


def mean_interval(samples: npt.ArrayLike) -> tuple[float, float, float]:
    """Sample mean and its normal 95% interval."""
    x = np.asarray(samples, dtype=float)
    m = float(x.mean())
    half = 1.96 * float(x.std(ddof=1)) / math.sqrt(x.size)
    return m, m - half, m + half


def load_specs(path: str | Path) -> list[str]:
    """The formulas of a specs file: one per line, ``#`` lines are comments."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    return [x.strip() for x in lines if x.strip() and not x.strip().startswith("#")]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write the DICE CTMDP as MODEL.json")
    parser.add_argument("--out", default="examples/dice/dice.json")
    parser.add_argument(
        "--reduced",
        action="store_true",
        help=f"switch only doors {', '.join(REDUCED_DOORS)} (the others stay open)",
    )
    args = parser.parse_args(argv)
    doors = REDUCED_DOORS if args.reduced else DOOR_NAMES
    data = build_dice(doors).to_json()
    data["description"] = (
        "DICE (seed ch. 3): 17 corridors, 10 intersections, 8 doors; switching doors "
        f"{', '.join(doors)} (others open); state = region_index * {1 << len(doors)} + door "
        "bits (bit i set: i-th switching door open); regions in the order C1..C17, I1..I10; "
        "see docs/dice.md"
    )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(data, separators=(",", ":")) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
