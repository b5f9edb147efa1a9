"""The simulator's seeded random streams: fixed spawn keys under ``SeedSequence(seed)``."""

from __future__ import annotations

import numpy as np

# Spawn tree under SeedSequence(seed): child 0 is the simulator; under it child `robot id`;
# under that child 0 = motion (slip), child 1 = sensing (label noise). Robots spawn their own
# streams under other children of the root (1, 2, ...), never under 0.
SIM_STREAM = 0
MOTION_STREAM = 0
SENSING_STREAM = 1


def sim_stream(seed: int, *key: int) -> np.random.Generator:
    """The generator at ``spawn_key=(SIM_STREAM, *key)``: what the nested ``spawn`` calls
    give, spelled out so a stream does not depend on how many siblings the run has."""
    seq = np.random.SeedSequence(seed, spawn_key=(SIM_STREAM, *key))
    return np.random.Generator(np.random.PCG64(seq))
