"""Observation classes with a confusion table (issue 16 part 3) in the MOMDP: exact likelihoods,
views that are distributions, converged bounds equal to the belief tree, two-class = the bits."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.momdp.belief_tree import belief_tree_value
from tests.agents.momdp.momdp_cases import CORRIDOR, TWO
from tlswarm.agents.momdp.hsvi import solve_hsvi
from tlswarm.agents.momdp.model import (
    Hidden,
    Momdp,
    MomdpError,
    SensorModel,
    candidate_classes,
    likelihood,
)
from tlswarm.core.scenario import Confusion, Uncertain
from tlswarm.wire.messages import Reading

# Three classes on the corridor case: the exit region, a void class no candidate holds, none.
TABLE = {
    "exit": {"exit": 0.7, "void": 0.1, "none": 0.2},
    "void": {"exit": 0.05, "void": 0.8, "none": 0.15},
    "none": {"exit": 0.12, "void": 0.08, "none": 0.8},
}
CONFUSION = Confusion(
    classes=("exit", "void", "none"),
    matrix=tuple(tuple(TABLE[t][o] for o in ("exit", "void", "none")) for t in TABLE),
)
# The TWO case with its overlapping candidate (1, 4) moved: a cell holds one class.
TWO_CLASSES = replace(
    TWO,
    name="two-classes",
    regions=(
        Uncertain(name="a", candidates=((1, 4), (3, 1)), prior=(0.6, 0.4)),
        Uncertain(name="b", candidates=((3, 4), (1, 3)), prior=(0.5, 0.5)),
    ),
)
TWO_TABLE = {
    "a": {"a": 0.75, "b": 0.05, "none": 0.2},
    "b": {"a": 0.1, "b": 0.6, "none": 0.3},
    "none": {"a": 0.1, "b": 0.15, "none": 0.75},
}


def _confusion(table: dict) -> Confusion:
    names = (*sorted(set(table) - {"none"}), "none")
    return Confusion(classes=names, matrix=tuple(tuple(table[t][o] for o in names) for t in names))


def _model(case, table: dict) -> Momdp:
    base = case.model()
    return Momdp(
        free=base.free,
        labels=np.array(
            [
                [
                    case.grid.labels[r, c] - {u.name for u in case.regions}
                    for c in range(case.grid.cols)
                ]
                for r in range(case.grid.rows)
            ],
            dtype=object,
        ),
        dfa=base.dfa,
        hidden=base.hidden,
        sensor=SensorModel(range=case.range, confusion=_confusion(table)),
        slip=case.slip,
        start=case.start,
    )


def _brute_likelihood(case, table: dict, cell, readings) -> list[float]:
    """P(readings | placement) written from the table alone: each candidate's true class is the
    region the placement puts there (else "none"); the own cell reads exactly."""
    out = []
    for pick in itertools.product(*(range(len(r.candidates)) for r in case.regions)):
        where = {r.candidates[j]: r.name for r, j in zip(case.regions, pick, strict=True)}
        p = 1.0
        for reading in readings:
            v = tuple(reading.cell)
            if v not in {c for r in case.regions for c in r.candidates}:
                continue
            seen = next((x for x in reading.labels if x in table), "none")
            true = where.get(v, "none")
            p *= float(seen == true) if v == tuple(cell) else table[true][seen]
        out.append(p)
    return out


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_likelihood_is_bayes_from_the_table(data) -> None:
    for case, table in ((CORRIDOR, TABLE), (TWO_CLASSES, TWO_TABLE)):
        hidden = Hidden.from_regions(case.regions)
        sensor = SensorModel(range=case.range, confusion=_confusion(table))
        cells = sorted({c for r in case.regions for c in r.candidates})
        at = data.draw(st.sampled_from(case.grid.free_cells()))
        seen = data.draw(st.lists(st.sampled_from(cells), unique=True))
        classes = sorted(table)
        readings = [
            Reading(
                cell=v,
                free=True,
                labels=tuple(x for x in [data.draw(st.sampled_from(classes))] if x != "none"),
            )
            for v in seen
        ]
        got = likelihood(hidden, sensor, at, readings)
        want = _brute_likelihood(case, table, at, readings)
        assert np.allclose(got, want, atol=1e-15), (got, want)


@pytest.mark.parametrize(("case", "table"), [(CORRIDOR, TABLE), (TWO_CLASSES, TWO_TABLE)])
def test_views_are_distributions_and_match_the_likelihood(case, table) -> None:
    model = _model(case, table)
    confusion = model.sensor.confusion
    for cell in case.grid.free_cells():
        view = model.view(cell)
        assert view.classes is not None and view.bits.shape == (len(view.z), 0)
        assert np.allclose(view.z.sum(axis=0), 1.0)  # per placement, over observations
        for o, row in enumerate(view.classes):
            readings = []
            for (k, _), c in zip(view.pairs, row, strict=True):
                name = confusion.classes[int(c)]
                readings.append(
                    Reading(
                        cell=model.hidden.cells[k],
                        free=True,
                        labels=() if name == "none" else (name,),
                    )
                )
            assert np.allclose(view.z[o], likelihood(model.hidden, model.sensor, cell, readings))


@pytest.mark.parametrize(
    ("case", "table", "horizons"), [(CORRIDOR, TABLE, (3, 4, 5)), (TWO_CLASSES, TWO_TABLE, (2, 4))]
)
def test_converged_bounds_equal_the_belief_tree(case, table, horizons) -> None:
    model = _model(case, table)
    args = case.oracle_args()
    for h in horizons:
        want = belief_tree_value(horizon=h, confusion=table, **args)
        sol, roots = solve_hsvi(model, horizon=h, epsilon=1e-9)
        b = sol.bounds(roots)
        assert abs(b.lower - want) < 1e-6 and abs(b.upper - want) < 1e-6, (h, b, want)


def test_the_two_class_table_is_the_bits() -> None:
    """fp/fn bits for one uncertain label = the table {exit: 1-fn | fn, none: fp | 1-fp}."""
    bits = CORRIDOR.model()
    table = _model(
        CORRIDOR,
        {
            "exit": {"exit": 1 - CORRIDOR.fn, "none": CORRIDOR.fn},
            "none": {"exit": CORRIDOR.fp, "none": 1 - CORRIDOR.fp},
        },
    )
    assert Confusion.two_class("exit", CORRIDOR.fp, CORRIDOR.fn) == table.sensor.confusion
    for cell in CORRIDOR.grid.free_cells():
        a, b = bits.view(cell), table.view(cell)
        # The same observations ("exit" reported = class index 0) with the same likelihoods.
        za = {tuple(row.tolist()): z for row, z in zip(a.bits, a.z, strict=True)}
        zb = {tuple((row == 0).tolist()): z for row, z in zip(b.classes, b.z, strict=True)}
        assert za.keys() == zb.keys()
        assert all(np.allclose(za[o], zb[o]) for o in za)
    for h in (3, 5):
        assert np.isclose(
            solve_hsvi(bits, horizon=h, epsilon=1e-9)[0].bounds(bits.start_beliefs()).lower,
            solve_hsvi(table, horizon=h, epsilon=1e-9)[0].bounds(table.start_beliefs()).lower,
        )


def test_inconsistent_tables_are_refused() -> None:
    hidden = Hidden.from_regions(TWO.regions)  # a and b share the candidate (1, 4)
    with pytest.raises(MomdpError, match=r"two classes on candidate \[1, 4\]"):
        candidate_classes(hidden, _confusion(TWO_TABLE))
    with pytest.raises(MomdpError, match=r"\['exit'\] are no class"):
        candidate_classes(Hidden.from_regions(CORRIDOR.regions), _confusion(TWO_TABLE))
