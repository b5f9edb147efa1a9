"""Generated chapter-5 worlds for the MOMDP benchmarks: random maps, candidates, priors, noise."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from tlswarm.coordinator.worldgen import generate

# Region names, the letter that marks the true cell on the map, and the task over them.
REGIONS = (("exit", "x"), ("base", "b"), ("hazard", "h"))
TASKS = {
    1: "F exit",
    2: "F (exit & F base)",
    3: "!hazard U (exit & (!hazard U base))",
}


@dataclass(frozen=True, kw_only=True)
class NoisyWorld:
    """One generated world: the scenario text and what was drawn."""

    text: str
    regions: int
    placements: int
    fp: float
    fn: float
    slip: float
    max_ticks: int
    confusion: dict[str, dict[str, float]] | None = None


def world(
    seed: int,
    *,
    rows: int = 20,
    cols: int = 20,
    regions: int = 3,
    candidates: int = 3,
    max_ticks: int = 500,
    threshold: float = 0.5,
    confusion: bool = False,
) -> NoisyWorld:
    """A worldgen building with ``regions`` uncertain regions of ``candidates`` cells each,
    random priors (Dirichlet), noise fp in [0.05, 0.2], fn in [0.05, 0.3], slip in [0, 0.15];
    the true placement drawn from the prior and marked on the map. With ``confusion`` the
    sensor is a random ``[sensing.confusion]`` table over the regions and ``none`` instead
    (each row: P(correct) in [0.6, 0.9], the rest spread by a Dirichlet draw)."""
    rng = np.random.default_rng(seed)
    w = generate(rows=rows, cols=cols, rooms=None, rng=rng)
    lines = [list(line) for line in w.text.splitlines()]
    free = [(r, c) for r, line in enumerate(lines) for c, ch in enumerate(line) if ch == "."]
    picks = rng.permutation(len(free))[: regions * candidates + 1]
    cells = [free[int(i)] for i in picks]
    start, cells = cells[0], cells[1:]
    fp = float(rng.uniform(0.05, 0.2))
    fn = float(rng.uniform(0.05, 0.3))
    slip = float(rng.uniform(0.0, 0.15))
    tables = []
    labels = []
    for k, (name, letter) in enumerate(REGIONS[:regions]):
        cands = cells[k * candidates : (k + 1) * candidates]
        prior = rng.dirichlet(np.full(candidates, 2.0))
        prior = np.round(prior, 6)
        prior[-1] = round(1.0 - float(prior[:-1].sum()), 6)
        truth = cands[int(rng.choice(candidates, p=prior / prior.sum()))]
        lines[truth[0]][truth[1]] = letter
        labels.append(f'{letter} = "{name}"')
        tables.append(
            f"[uncertain.{name}]\ncandidates = {json.dumps([list(c) for c in cands])}\n"
            f"prior = {json.dumps([float(p) for p in prior])}\n"
        )
    text = "\n".join("".join(line) for line in lines)
    table = None
    sensing = f"[sensing]\nrange = 2\nfalse_positive = {fp:.4f}\nfalse_negative = {fn:.4f}\n"
    if confusion:
        classes = [name for name, _ in REGIONS[:regions]] + ["none"]
        table = {}
        for true in classes:
            right = float(rng.uniform(0.6, 0.9))
            rest = rng.dirichlet(np.full(len(classes) - 1, 1.0)) * (1.0 - right)
            row = dict(
                zip([c for c in classes if c != true], (float(x) for x in rest), strict=True)
            )
            row[true] = right
            row = {c: round(v, 6) for c, v in row.items()}
            row[true] = round(1.0 - sum(v for c, v in row.items() if c != true), 6)
            table[true] = row
        rows = "\n".join(
            f"{true} = {{ " + ", ".join(f"{c} = {v}" for c, v in row.items()) + " }"
            for true, row in table.items()
        )
        sensing = f"[sensing]\nrange = 2\n[sensing.confusion]\n{rows}\n"
    toml = (
        f'[run]\nname = "gen{seed}"\nseed = {seed}\nmax_ticks = {max_ticks}\n'
        f'[world]\nmap = """\n{text}\n"""\nknown = "all"\n'
        f"[labels]\n" + "\n".join(labels) + "\n" + sensing + f"[motion]\nslip = {slip:.4f}\n"
        f'[task]\nformula = "{TASKS[regions]}"\nthreshold = {threshold}\n'
        + "\n".join(tables)
        + f"\n[[robot]]\nstart = {json.dumps(list(start))}\n"
    )
    return NoisyWorld(
        text=toml,
        regions=regions,
        placements=candidates**regions,
        fp=fp,
        fn=fn,
        slip=slip,
        max_ticks=max_ticks,
        confusion=table,
    )
