"""Our MOMDP values against Storm's POMDP belief exploration on the same model (DRN export)."""

from __future__ import annotations

import os

import pytest

from tests.agents.momdp.momdp_cases import CORRIDOR, TWO
from tlswarm.agents.momdp.hsvi import Hsvi
from tlswarm.agents.momdp.model import to_drn
from tlswarm.agents.momdp.solve import solve

if os.environ.get("CI") != "true":  # in CI a missing stormpy must fail, not skip
    pytest.importorskip("stormpy")
import stormpy
import stormpy.io
import stormpy.pomdp


def storm_bounds(model, horizon, tmp_path, *, size=None, seconds=None, resolution=3):
    path = tmp_path / f"m{horizon}.drn"
    path.write_text(to_drn(model, horizon))
    options = stormpy.io.DirectEncodingParserOptions()
    options.build_choice_labeling = True
    pomdp = stormpy.build_model_from_drn(str(path), options=options)
    prop = stormpy.parse_properties('Pmax=? [F "goal"]')[0]
    low = stormpy.pomdp.verify_with_belief_unfolding(
        pomdp, prop, max_exploration_size=size, max_exploration_time=seconds
    )
    high = stormpy.pomdp.verify_with_belief_discretization(pomdp, prop, resolution=resolution)
    return low.value, low.completed_exploration, high.value


@pytest.mark.parametrize(
    ("case", "horizon"),
    [(CORRIDOR, 4), (CORRIDOR, 6), (TWO, 5)],
    ids=["corridor-4", "corridor-6", "two-5"],
)
def test_finite_horizon_values_lie_in_storms_bounds(case, horizon, tmp_path) -> None:
    model = case.model()
    ours = solve(model, horizon=horizon).bounds()
    low, complete, high = storm_bounds(model, horizon, tmp_path)
    assert low - 1e-6 <= ours.lower <= high + 1e-6
    assert low - 1e-6 <= ours.upper <= high + 1e-6
    if complete:  # a completely unfolded finite belief MDP is exact
        assert abs(ours.lower - low) < 1e-6


def test_unbounded_bounds_overlap_storms(tmp_path) -> None:
    model = TWO.model()
    ours = solve(model, horizon=None, max_beliefs=300, max_iter=200).bounds()
    low, _, high = storm_bounds(model, None, tmp_path, size=300, seconds=10, resolution=2)
    assert ours.lower <= high + 1e-6 and low <= ours.upper + 1e-6


@pytest.mark.parametrize(
    ("case", "horizon"), [(CORRIDOR, 6), (TWO, 5)], ids=["corridor-6", "two-5"]
)
def test_hsvi_bounds_lie_in_storms_bounds(case, horizon, tmp_path) -> None:
    model = case.model()
    roots = model.start_beliefs()
    ours = Hsvi(model, horizon=horizon).improve(roots, epsilon=1e-9).bounds(roots)
    low, complete, high = storm_bounds(model, horizon, tmp_path)
    assert low - 1e-6 <= ours.lower <= ours.upper <= high + 1e-6
    if complete:
        assert abs(ours.lower - low) < 1e-6


def test_hsvi_unbounded_bounds_overlap_storms(tmp_path) -> None:
    model = TWO.model()
    roots = model.start_beliefs()
    ours = Hsvi(model, horizon=None).improve(roots, max_trials=100).bounds(roots)
    low, _, high = storm_bounds(model, None, tmp_path, size=300, seconds=10, resolution=2)
    assert ours.lower <= high + 1e-6 and low <= ours.upper + 1e-6
