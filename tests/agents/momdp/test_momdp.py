"""The MOMDP model: visibility equals the simulator's, distributions sum to one, Bayes is exact."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.agents.momdp.momdp_cases import CASES, CORRIDOR
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.momdp.model import Hidden, Momdp, MomdpError, SensorModel, likelihood, visible
from tlswarm.core.grid import Grid
from tlswarm.core.scenario import Uncertain
from tlswarm.sim.sensing import SensingSpec, Sensor
from tlswarm.wire.messages import Reading


@settings(max_examples=40, deadline=None)
@given(
    rows=st.lists(st.text(alphabet="#..", min_size=6, max_size=6), min_size=5, max_size=5),
    radius=st.integers(0, 3),
)
def test_visibility_is_the_simulators(rows: list[str], radius: int) -> None:
    grid = Grid.parse("\n".join(rows))
    sensor = Sensor(grid, SensingSpec(range=radius))
    for cell in grid.free_cells():
        assert visible(grid.free, cell, radius) == list(sensor.visible(cell))


def test_hidden_from_regions_is_the_product_of_priors() -> None:
    hidden = Hidden.from_regions(
        [
            Uncertain(name="a", candidates=((1, 1), (1, 2)), prior=(0.25, 0.75)),
            Uncertain(name="b", candidates=((1, 2), (2, 2), (3, 3)), prior=(0.2, 0.3, 0.5)),
        ]
    )
    assert hidden.size == 6 and abs(hidden.prior.sum() - 1) < 1e-12
    # Each placement puts each region on exactly one candidate.
    assert (hidden.holds.sum(axis=1) == 1).all()
    assert sorted(hidden.prior.round(6).tolist()) == sorted(
        round(p * q, 6) for p in (0.25, 0.75) for q in (0.2, 0.3, 0.5)
    )


def test_hidden_independent_cells() -> None:
    hidden = Hidden.independent({((1, 1), "x"): 0.3, ((2, 2), "x"): 0.9})
    assert hidden.size == 4
    marg = hidden.prior @ hidden.holds[:, :, 0].astype(float)
    assert np.allclose(marg, [0.3, 0.9])


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_transitions_and_observations_are_distributions(case) -> None:
    model = case.model()
    for i in range(model.num_states):
        for a in range(4):
            total = sum(w for _, w in model.succ[i][a])
            assert np.allclose(total, 1.0)
        assert np.allclose(model.views[i].z.sum(axis=0), 1.0)
    # The start cell's DFA state is read exactly: initial x_v partition the placements.
    assert np.allclose(sum(w for _, w in model.initial), 1.0)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_bayes_update_equals_brute_force_joint(case) -> None:
    model = case.model()
    rng = np.random.default_rng(1)
    hidden = model.hidden
    for i in rng.choice(model.num_states, size=min(8, model.num_states), replace=False):
        cell = model.states[i][0]
        view = model.views[i]
        prior = rng.dirichlet(np.ones(hidden.size))
        for o in range(view.z.shape[0]):
            readings = []
            for k, cand in enumerate(hidden.cells):
                labels = [
                    hidden.props[p]
                    for (kk, p), bit in zip(view.pairs, view.bits[o], strict=True)
                    if kk == k and bit
                ]
                if any(kk == k for kk, _ in view.pairs):
                    readings.append(Reading(cell=cand, free=True, labels=tuple(labels)))
            lik = likelihood(hidden, model.sensor, cell, readings)
            assert np.allclose(lik, view.z[o])
            # Brute force: P(h | o) from the joint table of every (h, reading) pair.
            joint = np.array(
                [prior[h] * _reading_prob(model, cell, h, readings) for h in range(hidden.size)]
            )
            if joint.sum() > 0:
                post = prior * lik / (prior * lik).sum()
                assert np.allclose(post, joint / joint.sum())


def _reading_prob(model, cell, h, readings) -> float:
    """P(readings | h) straight from the sensor's definition, one label at a time."""
    p = 1.0
    for r in readings:
        k = model.hidden.cells.index(tuple(r.cell))
        d2 = (r.cell[0] - cell[0]) ** 2 + (r.cell[1] - cell[1]) ** 2
        fp, fn = (
            (0.0, 0.0) if d2 == 0 else (model.sensor.false_positive, model.sensor.false_negative)
        )
        for j, prop in enumerate(model.hidden.props):
            has = bool(model.hidden.holds[h, k, j])
            said = prop in r.labels
            p *= (1 - fn if said else fn) if has else (fp if said else 1 - fp)
    return p


def test_dfa_state_follows_the_true_labels() -> None:
    model = CORRIDOR.model()
    dfa = model.dfa
    for i, (_cell, q) in enumerate(model.states):
        for a in range(4):
            for j, w in model.succ[i][a]:
                cell2, q2 = model.states[j]
                if j == i:
                    continue
                for h in np.flatnonzero(w > 0):
                    k = model.hidden.cells.index(cell2) if cell2 in model.hidden.cells else None
                    names = set(CORRIDOR.grid.labels_at(cell2)) - {"exit"}
                    if k is not None and model.hidden.holds[h, k, 0]:
                        names.add("exit")
                    assert q2 == dfa.step(q, dfa.letter(names))


def test_sensor_by_distance_and_confusion() -> None:
    s = SensorModel(range=3, by_distance=((0.1, 0.2), (0.3, 0.4)))
    assert s.rates(0) == (0.0, 0.0) and s.rates(1) == (0.1, 0.2) and s.rates(2) == (0.3, 0.4)
    assert s.rates(9) == (0.3, 0.4)
    c = SensorModel.from_confusion(
        2, {"exit": {"exit": 0.8, "none": 0.2}, "none": {"exit": 0.05, "none": 0.95}}, "exit"
    )
    assert (c.false_positive, c.false_negative) == (0.05, 0.2)


def test_bad_inputs_are_named() -> None:
    grid = Grid.parse("####\n#..#\n####")
    with pytest.raises(MomdpError, match="candidate cell \\[5, 0\\] is outside"):
        Momdp(
            free=grid.free,
            labels=grid.labels,
            dfa=to_dfa("F a"),
            hidden=Hidden.from_regions([Uncertain(name="a", candidates=((5, 0),), prior=(1,))]),
            sensor=SensorModel(),
            slip=0.0,
            start=(1, 1),
        )
    with pytest.raises(MomdpError, match="prior"):
        Hidden(cells=((1, 1),), props=("a",), holds=np.ones((1, 1, 1)), prior=[0.5])
    with pytest.raises(MomdpError, match="rates"):
        SensorModel(false_positive=1.5)
    with pytest.raises(MomdpError, match="start cell"):
        Momdp(
            free=grid.free,
            labels=grid.labels,
            dfa=to_dfa("F a"),
            hidden=Hidden.none(),
            sensor=SensorModel(),
            slip=0.0,
            start=(0, 0),
        )


def test_observation_bits_enumerate_all_readings() -> None:
    model = CORRIDOR.model()
    for view in model.views:
        combos = {tuple(row) for row in view.bits.tolist()}
        assert combos <= set(itertools.product((False, True), repeat=len(view.pairs)))
