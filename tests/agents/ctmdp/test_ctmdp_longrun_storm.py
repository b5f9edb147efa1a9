"""Storm's long-run averages (LRA on the Markov automaton) against both long-run paths."""

from __future__ import annotations

import numpy as np
import pytest

from tests.agents.ctmdp.test_storm_oracle import _random_model, _storm
from tlswarm.agents.ctmdp.longrun import long_run_average


@pytest.mark.parametrize(("seed", "n"), [(0, 7), (1, 7), (2, 7), (3, 30), (4, 30), (5, 60)])
def test_iterated_and_lp_long_run_equal_storm(seed, n, tmp_path):
    m = _random_model(np.random.default_rng(900 + seed), n)
    for opt in ("max", "min"):
        storm = _storm(m, f'LRA{opt}=? ["safe"]', tmp_path)
        for method in ("lp", "iterate"):
            ours = long_run_average(m, m.label("safe"), maximise=opt == "max", method=method)
            assert np.max(np.abs(ours.values - storm)) <= 1e-6, method
