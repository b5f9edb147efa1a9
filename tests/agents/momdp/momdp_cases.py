"""Small MOMDP instances shared by the MOMDP tests, with the belief-tree oracle's arguments."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.momdp.hsvi import Hsvi
from tlswarm.agents.momdp.model import ACTIONS, Hidden, Momdp, SensorModel, visible
from tlswarm.core.grid import Grid
from tlswarm.core.scenario import Uncertain


@dataclass(frozen=True)
class Case:
    name: str
    grid: Grid
    task: str
    regions: tuple[Uncertain, ...]
    slip: float
    fp: float
    fn: float
    range: int
    start: tuple[int, int]

    def model(self) -> Momdp:
        uncertain = {r.name for r in self.regions}
        labels = self.grid.labels.copy()
        for r, c in self.grid.free_cells():
            labels[r, c] = self.grid.labels[r, c] - uncertain
        return Momdp(
            free=self.grid.free,
            labels=labels,
            dfa=to_dfa(self.task),
            hidden=Hidden.from_regions(self.regions),
            sensor=SensorModel(range=self.range, false_positive=self.fp, false_negative=self.fn),
            slip=self.slip,
            start=self.start,
        )

    def oracle_args(self) -> dict:
        """Keyword arguments of ``belief_tree_value`` (the horizon left out)."""
        import itertools

        uncertain = {r.name for r in self.regions}
        labels = {c: self.grid.labels_at(c) - uncertain for c in self.grid.free_cells()}
        placements = []
        for pick in itertools.product(*(range(len(r.candidates)) for r in self.regions)):
            where: dict = {}
            p = 1.0
            for region, j in zip(self.regions, pick, strict=True):
                cell = region.candidates[j]
                where[cell] = where.get(cell, frozenset()) | {region.name}
                p *= region.prior[j]
            placements.append((where, p))
        free = self.grid.free
        return dict(
            free=free.tolist(),
            labels=labels,
            dfa=to_dfa(self.task),
            placements=placements,
            slip=self.slip,
            false_positive=self.fp,
            false_negative=self.fn,
            visible=lambda c: visible(free, c, self.range),
            start=self.start,
        )


CORRIDOR = Case(
    name="corridor",
    grid=Grid.parse("#######\n#b...x#\n#.#.#.#\n#x...x#\n#######", {"b": "base", "x": "exit"}),
    task="F (exit & F base)",
    regions=(Uncertain(name="exit", candidates=((1, 5), (3, 1), (3, 5)), prior=(0.5, 0.3, 0.2)),),
    slip=0.1,
    fp=0.1,
    fn=0.2,
    range=2,
    start=(1, 1),
)

TWO = Case(
    name="two-regions",
    grid=Grid.parse("######\n#....#\n#.##.#\n#....#\n######"),
    task="F a & F b",
    regions=(
        Uncertain(name="a", candidates=((1, 4), (3, 1)), prior=(0.6, 0.4)),
        Uncertain(name="b", candidates=((3, 4), (1, 4)), prior=(0.5, 0.5)),
    ),
    slip=0.2,
    fp=0.15,
    fn=0.25,
    range=1,
    start=(1, 1),
)

AVOID = Case(
    name="avoid",
    grid=Grid.parse("#####\n#...#\n#.#.#\n#...#\n#####"),
    task="!void U goal",
    regions=(
        Uncertain(name="void", candidates=((1, 2), (2, 1)), prior=(0.5, 0.5)),
        Uncertain(name="goal", candidates=((3, 3), (1, 3)), prior=(0.7, 0.3)),
    ),
    slip=0.0,
    fp=0.2,
    fn=0.1,
    range=2,
    start=(1, 1),
)

CASES = (CORRIDOR, TWO, AVOID)


def walk_policy(
    sol: Hsvi, model: Momdp, roots: Any, horizon: int, rng: np.random.Generator, *, tolerance: float
) -> None:
    """Sampled runs of the policy: the chosen action's lookahead never below the lower bound."""
    i, _, b = roots[int(rng.integers(len(roots)))]
    h = int(rng.choice(model.hidden.size, p=b))
    for k in range(horizon, 0, -1):
        if model.terminal(i):
            return
        a = ACTIONS.index(sol.action(i, b, k))
        # Readings of mass <= 1e-15 are left out of the lookahead (Hsvi.children): with
        # thousands of possible readings in view that is up to ~1e-11 per step.
        assert sol.lookahead(i, b, k)[a] >= sol.lower(i, b, k) - tolerance
        succ = model.succ[i][a]
        p = np.array([w[h] for _, w in succ])
        j, w = succ[int(rng.choice(len(succ), p=p / p.sum()))]
        z = model.views[j].z
        o = int(rng.choice(z.shape[0], p=z[:, h] / z[:, h].sum()))
        b = b * w * z[o]
        b = b / b.sum()
        i = j
