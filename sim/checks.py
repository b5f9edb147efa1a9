"""Determinism checks: step a world twice (or in two processes) with one seed and compare obs."""

from __future__ import annotations

import argparse
import hashlib
import sys
from collections.abc import Iterator, Sequence

import numpy as np

from tlswarm.core.grid import Grid
from tlswarm.sim.sensing import SensingSpec
from tlswarm.sim.world import ACTIONS, RobotSetup, World, make_noise
from tlswarm.wire.codec import encode

# A small built-in world with walls, labels, a corridor and several robots, so that a check run
# exercises collisions, line of sight, label noise, slip and radio neighbours.
DEMO_MAP = """
############
#a...#....b#
#.##.#.##..#
#....#..#..#
#.#......#.#
#...##.c...#
############
"""


def demo_world(*, noise: float = 0.1, slip: float = 0.1) -> World:
    """The built-in check world: 4 robots, range-2 sensing with ``noise`` fp/fn rates."""
    return World(
        grid=Grid.parse(DEMO_MAP),
        cell_size=1.0,
        control_period=0.1,
        robots=(
            RobotSetup(id=0, start=(1, 1), comm_range=4.0),
            RobotSetup(id=1, start=(1, 3), comm_range=3.0),
            RobotSetup(id=2, start=(3, 6), comm_range=5.0),
            RobotSetup(id=3, start=(5, 10), comm_range=2.0),
        ),
        sensing=SensingSpec(range=2, false_positive=noise, false_negative=noise),
        slip=slip,
    )


def run_obs(
    world: World, seed: int, ticks: int, action_seed: int, fail_at: dict[int, int] | None = None
) -> Iterator[bytes]:
    """Encoded obs of every tick (tick 0 included) under random actions from ``action_seed``.

    ``fail_at`` maps a robot id to the tick at which it is declared failed.
    """
    noise = make_noise(seed, [r.id for r in world.robots])
    actions_rng = np.random.default_rng(action_seed)
    state, obs = world.reset(noise)
    yield from (encode(o) for o in obs)
    for _ in range(ticks):
        fail = [i for i, k in (fail_at or {}).items() if k == state.tick]
        live = [i for i in state.live if i not in fail]
        picks = actions_rng.integers(0, len(ACTIONS), size=len(live))
        actions = {i: ACTIONS[int(p)] for i, p in zip(live, picks, strict=True)}
        state, obs = world.step(state, actions, noise, fail=fail)
        yield from (encode(o) for o in obs)


def digest(seed: int, ticks: int, action_seed: int = 0) -> str:
    """SHA-256 over the encoded obs of a fresh demo world: equal across runs and processes."""
    h = hashlib.sha256()
    for payload in run_obs(demo_world(), seed, ticks, action_seed, fail_at={3: ticks // 2}):
        h.update(payload)
        h.update(b"\n")
    return h.hexdigest()


def first_divergence(a: Sequence[bytes], b: Sequence[bytes]) -> int | None:
    """Index of the first differing payload (or length mismatch), None when identical."""
    for k, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return k
    return None if len(a) == len(b) else min(len(a), len(b))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tlswarm.sim.checks", description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--ticks", type=int, default=200)
    parser.add_argument("--action-seed", type=int, default=0)
    args = parser.parse_args(argv)
    first = list(run_obs(demo_world(), args.seed, args.ticks, args.action_seed))
    second = list(run_obs(demo_world(), args.seed, args.ticks, args.action_seed))
    where = first_divergence(first, second)
    if where is not None:
        print(f"diverged at payload {where}", file=sys.stderr)
        return 1
    print(digest(args.seed, args.ticks, args.action_seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
